"""How tensors cross the compiled graphs' boundaries: masks as uint8, batch dimensions marked dynamic.

Inductor's CPU code loads and stores bool tensors element by element, so the (B, N) masks travel as uint8 views
and are 0/1 floats inside the graphs, where that code vectorises.
"""

from __future__ import annotations

import torch
from torch import Tensor


def as_mask(flags: Tensor) -> Tensor:
    """A bool mask from a uint8 (or bool) one, by way of float: inductor's CPU code vectorises that."""
    return flags.float() > 0.5


def as_flags(mask: Tensor) -> Tensor:
    """A uint8 0/1 tensor from a bool mask, by way of float (see `as_mask`); `.view(torch.bool)` reads it back."""
    return torch.where(mask, 1.0, 0.0).to(torch.uint8)


def dynamic_batch(*tensors: Tensor | None) -> tuple[Tensor | None, ...]:
    """Views of `tensors` (n, ...) whose first dimension the compiled graphs take as dynamic (one graph for
    any n); Nones pass as they are. A mark stays with its tensor, hence views; n == 1 is doubled, as size 1
    would be specialised."""
    if tensors[0].shape[0] == 1:
        tensors = tuple(None if x is None else torch.cat((x, x)) for x in tensors)
    else:
        tensors = tuple(None if x is None else x.view(x.shape) for x in tensors)
    for x in tensors:
        if x is not None:
            torch._dynamo.mark_dynamic(x, 0)
    return tensors
