"""Adapters over `qnav.sim`: a batched TorchRL env, Gymnasium envs, rendering. None adds physics.

The TorchRL env is imported on first use, so `gym.make` needs neither torchrl nor tensordict (`qnav[torchrl]`).
"""

from __future__ import annotations

from typing import Any

from qnav.envs.render import render_world

__all__ = ["NavigationEnv", "make_env", "render_world"]


def __getattr__(name: str) -> Any:
    """`NavigationEnv` and `make_env` from `qnav.envs.torchrl_env`, imported when first asked for."""
    if name in ("NavigationEnv", "make_env"):
        from qnav.envs import torchrl_env

        return getattr(torchrl_env, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
