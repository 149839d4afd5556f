# Does a brain trained in one room work in others (issue 33)? Brains trained in the paper's office (the defaults)
# and brains trained on 64 generated floor plans (layout seeds 0-63, a plan drawn afresh each episode), with the
# potential field and the greedy chaser, judged on the office, on generated plans no training used (seeds from
# 10,000), on the other presets' rooms and on a shipped robot map (qnav/maps/apartment.yaml). The dynamic preset's
# objects, speeds and rewards throughout; counts follow each plan's free area (docs/world.md).
name: generalisation
arms:
  office: []
  procedural: [scenario.layout=procedural, scenario.layout_pool=64]
reference: procedural  # the question: does training on many plans carry over where the office brain does not
baselines: [potential_field, greedy]
train_seeds: [0, 1, 2]
ceiling: false  # the privileged planner's eager ticks on six rooms; its row on the office is in the dynamic study
scenarios: [dynamic]
variants:
  unseen_plans: [scenario.layout=procedural, scenario.layout_seed=10000, scenario.layout_pool=64]  # 64 new plans
  unseen_plan_10000: [scenario.layout=procedural, scenario.layout_seed=10000]  # one of them, in every world
  corridor: [scenario.layout=corridor]
  warehouse: [scenario.layout=warehouse]
  apartment_map: [scenario.layout=map, scenario.map=apartment]
