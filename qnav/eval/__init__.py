"""Evaluation: policies run on the simulator, figures computed from its ground truth (metrics.md)."""

from qnav.baselines import random_policy  # the random baseline, the reference every evaluation has
from qnav.eval.rollout import EVAL_SEED_OFFSET, evaluate

__all__ = ["EVAL_SEED_OFFSET", "evaluate", "random_policy"]
