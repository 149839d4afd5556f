"""Evaluation: policies run on the simulator, figures computed from its ground truth (metrics.md)."""

from qnav.eval.rollout import EVAL_SEED_OFFSET, evaluate, random_policy

__all__ = ["EVAL_SEED_OFFSET", "evaluate", "random_policy"]
