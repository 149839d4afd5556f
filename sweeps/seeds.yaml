# @package _global_
# One recipe over 3 training seeds (3 jobs): a brain is one draw, a claim about a config is made over seeds
# (metrics.md). The parent run pools them with a Student's t interval.
# qnav train -m +sweep=seeds [the recipe's overrides]
hydra:
  sweeper:
    params:
      seed: 0,1,2
