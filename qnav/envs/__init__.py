"""Adapters over `qnav.sim`: a batched TorchRL env, Gymnasium envs, rendering. None adds physics."""

from qnav.envs.render import render_world
from qnav.envs.torchrl_env import NavigationEnv, make_env

__all__ = ["NavigationEnv", "make_env", "render_world"]
