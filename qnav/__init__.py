"""qnav: configuration-driven experiments in learning-based mobile-robot navigation."""

from __future__ import annotations

from typing import Any

from qnav.cpu import load_mkl_shim

load_mkl_shim()  # before torch loads MKL: its AVX-512 kernels on AMD processors too (qnav/cpu.py)

try:
    import gymnasium
except ModuleNotFoundError:  # `qnav.sim` alone needs torch only (`python -m qnav.sim.bench` on a bare GPU host)
    gymnasium = None

__version__ = "0.1.0"

GYM_ID = "qnav/Navigation-v0"
if gymnasium is not None and GYM_ID not in gymnasium.registry:
    gymnasium.register(  # gym.make(GYM_ID, scenario=...), and gym.make_vec(GYM_ID, num_envs=B) for B batched worlds
        GYM_ID,
        entry_point="qnav.envs.gym_env:NavigationGymEnv",
        vector_entry_point="qnav.envs.gym_env:NavigationVectorEnv",
    )


def make_env(*args: Any, **kwargs: Any):
    """A batched TorchRL env; see `qnav.envs.torchrl_env.make_env` (imported lazily: torchrl is heavy)."""
    from qnav.envs.torchrl_env import make_env as _make_env

    return _make_env(*args, **kwargs)
