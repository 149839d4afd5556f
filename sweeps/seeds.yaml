# @package _global_
# How much does one recipe vary over training seeds? (3 jobs) A brain is one draw: a claim about a config is
# made over seeds (metrics.md), and the parent run pools them with a Student's t interval.
# qnav train -m +sweep=seeds [the recipe's overrides]
hydra:
  sweeper:
    params:
      seed: 0,1,2
