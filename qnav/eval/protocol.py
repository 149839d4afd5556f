"""The evaluation protocol (docs/metrics.md, "The protocol"): how many worlds, ticks and seeds a figure is measured
over, and which seeds belong to which use. `evaluate()` and every command that evaluates (training's final
evaluation, `qnav evaluate`, `qnav report`, `qnav study`, `qnav tune`) take their defaults from here."""

NUM_ENVS = 64  # worlds per evaluation seed, stepped together
STEPS = 1000  # recorded ticks per world and seed (a continuing scenario: raised to reach MIN_TICKS)
BURN_IN = 10_000  # unrecorded ticks first in a continuing scenario: its item population needs them to settle
MIN_TICKS = 500_000  # the fewest robot-ticks a continuing scenario is measured over, all seeds together

# Two disjoint sets of seeds. Development seeds are what `qnav evaluate`, `qnav tune`, training's own evaluation and
# every search over levers look at; report seeds only `qnav study` and `qnav report` use, so no choice is ever made
# on the worlds a published figure comes from.
DEV_SEEDS = (0, 1, 2, 3, 4)  # the default of `qnav evaluate`
TRAINING_EVAL_SEEDS = DEV_SEEDS[:3]  # a training run's final evaluation (and `evaluate()`'s default): three of them
TUNE_SEEDS = (100, 101, 102)  # development seeds too: those `qnav tune` scores trials on
REPORT_SEEDS = (1000, 1001, 1002, 1003, 1004)  # `qnav study`, `qnav report`; a choice made on them moves to 1005-
