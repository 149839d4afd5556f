# @package _global_
# Does a safety penalty buy distance from obstacles, and what does it cost in targets? (5 jobs; k = 0 is off)
# qnav train -m +sweep=reward_safety. Reward per step includes the penalty, so jobs are ranked by contacts.
algo:
  total_frames: 1000000
hydra:
  sweeper:
    params:
      scenario.reward.safety_penalty: 0.0,0.05,0.1,0.25,0.5
tracking:
  sweep_metric: contacts_per_1k
  sweep_goal: minimize
