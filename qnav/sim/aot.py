"""A single world's tick compiled ahead of time (AOTInductor), for the single-robot Gymnasium env's speed.

At B = 1 a tick's compute is small and the `torch.compile`d graph's call costs most of it: dynamo's frame and
guards, and inductor's Python wrapper allocating each buffer. The same graph built by AOTInductor runs from
one C++ call. It is built once per scenario, torch version, CPU, thread count and simulator code, and kept as
a package in inductor's cache directory, from which later worlds of that scenario load it without building.
"""

from __future__ import annotations

import hashlib
import os
import platform
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path

import torch
from torch import Tensor

from qnav.cpu import cache_dir, cpu_flags

SOURCES = Path(__file__).parent  # the simulator's code: a change to any of it builds anew


def cache_path(key: str) -> Path:
    """Where the package of `key` lives: inductor's cache directory, named by everything its code depends on."""
    digest = hashlib.sha256()
    machine = (torch.__version__, platform.machine(), cpu_flags(), str(torch.get_num_threads()))
    for part in (*machine, key):
        digest.update(part.encode())
    for source in sorted(SOURCES.glob("*.py")):
        digest.update(source.read_bytes())
    return cache_dir() / "qnav_aot" / f"{digest.hexdigest()[:32]}.pt2"


class _Tick(torch.nn.Module):
    """`tick` over the tensors it takes, the Nones of `example` put back in their places (export wants
    tensors)."""

    def __init__(self, tick: Callable, example: tuple[Tensor | None, ...]) -> None:
        super().__init__()
        self.tick, self.none_at = tick, [i for i, x in enumerate(example) if x is None]

    def forward(self, *tensors: Tensor):
        args = list(tensors)
        for i in self.none_at:
            args.insert(i, None)
        return self.tick(*args)


def compile_tick(tick: Callable, example: tuple[Tensor | None, ...], key: str, options: dict) -> Callable:
    """`tick` as a function of the same arguments and results (tuples of tensors and Nones), run by an
    AOTInductor package built from `example` with inductor `options`, or loaded from the cache under `key`.

    The package takes the tensors in `example`'s shapes, dtypes and (contiguous) strides, unchecked, as the
    world's state always is; the Nones must stay None."""
    path = cache_path(key)
    if torch._inductor.config.force_disable_caches or not path.exists():
        module = _Tick(tick, example)
        tensors = tuple(x for x in example if x is not None)
        program = torch.export.export(module, tensors, strict=False)
        path.parent.mkdir(parents=True, exist_ok=True)
        with (
            tempfile.NamedTemporaryFile(dir=path.parent, suffix=".pt2", delete=False) as part,
            warnings.catch_warnings(),
            # the build writes into this setting's dict, which is part of inductor's cache keys: without a dict of
            # its own, the process's later graphs would miss the cache that other processes fill
            torch._inductor.config.patch({"aot_inductor.metadata": {}}),
        ):
            warnings.simplefilter("ignore", FutureWarning)  # torch's packaging uses its own deprecated pytree API
            torch._inductor.aoti_compile_and_package(program, package_path=part.name, inductor_configs=options)
        os.replace(part.name, path)  # whole or not at all: another process may be loading it
    run = torch._inductor.aoti_load_package(str(path)).loader.run
    results = tick(*example)  # the results' nesting, from one eager call
    rebuild = rebuilder(results)
    # the package's flat results keep the Nones in their places, which `rebuild` relies on: checked once
    flat = run([x for x in example if x is not None])
    leaves = torch.utils._pytree.tree_leaves(results, is_leaf=lambda x: x is None)
    assert [x is None for x in flat] == [x is None for x in leaves], "unexpected layout of the package's results"

    def call(*args: Tensor | None):
        return rebuild(run([x for x in args if x is not None]))

    return call


def rebuilder(results: tuple) -> Callable[[list[Tensor | None]], tuple]:
    """A function that nests the package's flat results (tensors, and Nones in their places) as `results` is
    nested: a tuple of tensors, Nones and tuples of tensors (pytree's general unflatten is slow next to the
    package's call)."""
    places, start = [], 0
    for item in results:
        if item is None or isinstance(item, Tensor):
            places.append((None, start, start + 1))
            start += 1
        else:
            assert all(isinstance(x, Tensor) for x in item), "tuples of tensors only"
            places.append((tuple, start, start + len(item)))
            start += len(item)

    def rebuild(flat: list[Tensor | None]) -> tuple:
        return tuple(flat[a] if kind is None else tuple(flat[a:b]) for kind, a, b in places)

    return rebuild
