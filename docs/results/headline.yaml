# The published tables: what each shows of which study, and where (`file:`, README.md by default), between
# <!-- headline:<id> --> and <!-- /headline:<id> --> (qnav/eval/headline.py renders them from
# docs/results/studies/<study>/summary.csv and comparisons.csv; `make results` ends with it, and
# tests/test_headline.py fails when a table or a ± figure of the README's headline or docs/results' index differs
# from the studies'). A cell's scenario, method and metric come from the table, its row or its column.
chase_columns: &chase_columns
  - {metric: reward_per_step, label: reward / step}
  - {metric: targets_per_1k, label: targets / 1k}
  - {metric: contacts_per_1k, label: contacts / 1k}
  - {metric: safety_rate, label: safety rate}
bold_note: &bold_note Bold, a figure on which the method beats the tuned potential field (paired, 95%).
tables:
  - id: dynamic
    study: dynamic
    scenario: dynamic
    title: dynamic preset (25 moving obstacles, 25 targets)
    bold_against: potential_field
    note: *bold_note
    columns: *chase_columns
    rows:
      - {method: dqn, label: qnav default DQN (3 training seeds), bold: true}
      - {method: potential_field, label: tuned potential field}
      - {method: greedy, label: greedy chaser}
      - {method: tabular_q, label: "tabular Q (the paper's Algorithm 1, 3 training seeds)"}
      - {method: random, label: random}
      - {method: oracle, label: "*oracle (privileged: it plans on the true state)*", italic: true}
  - id: stationary
    study: stationary
    scenario: stationary
    title: "stationary preset (60 still objects; `scenario=stationary`, its own recipe)"
    bold_against: potential_field
    note: *bold_note
    columns: *chase_columns
    rows:
      - {method: dqn, label: qnav DQN (3 training seeds), bold: true}
      - {method: potential_field, label: tuned potential field}
      - {method: greedy, label: greedy chaser}
      - {method: random, label: random}
      - {method: oracle, label: "*oracle (privileged)*", italic: true}
  - id: waterworld
    study: waterworld
    scenario: waterworld
    title: "WaterWorld (`experiment=waterworld`, at steady state)"
    bold_against: potential_field
    note: *bold_note
    columns:
      - {metric: reward_per_step, label: reward / tick}
      - {metric: targets_per_1k, label: targets / 1k}
      - {metric: contacts_per_1k, label: poison / 1k}
      - {metric: safety_rate, label: safety rate}
    rows:
      - {method: dqn, label: qnav DQN (3 training seeds), bold: true}
      - {method: potential_field, label: tuned potential field}
      - {method: greedy, label: greedy chaser}
      - {method: random, label: random}
      - {method: oracle, label: "*oracle (privileged)*", italic: true}
  - id: generalisation
    study: generalisation
    metric: reward_per_step
    title: generalisation, reward / step
    bold_against: potential_field
    note: *bold_note
    columns:
      - {method: office, label: office brains}
      - {method: procedural, label: brains of 64 generated plans}
      - {method: potential_field, label: potential field}
    rows:
      - {scenario: dynamic, label: "the office (`dynamic`, where the office brains trained)"}
      - {scenario: unseen_plans, label: "64 generated plans no training used (seeds 10,000+)"}
      - {scenario: corridor, label: "`corridor`"}
      - {scenario: warehouse, label: "`warehouse`"}
      - {scenario: apartment_map, label: "the shipped robot map `apartment` (its own size)"}
  - id: robustness
    study: robustness
    title: "robustness: the defaults' 3 brains, one change each"
    bold_against: potential_field
    note: *bold_note
    columns:
      - {method: dqn, metric: reward_per_step, label: DQN reward / step}
      - {method: potential_field, metric: reward_per_step, label: potential field}
      - {method: dqn, metric: contacts_per_1k, label: DQN contacts / 1k}
      - {method: potential_field, metric: contacts_per_1k, label: potential field}
    rows:
      - {scenario: dynamic, label: "`dynamic` as trained"}
      - {scenario: obstacles_40, label: "40 obstacles, not 25"}
      - {scenario: objects_fast, label: objects twice as fast}
      - {scenario: laser_noise_10, label: "laser range noise, std 10"}
      - {scenario: rays_dropped_20pct, label: 20% of rays dropped}
      - {scenario: latency_2, label: 2 ticks of action latency}
      - {scenario: crowd, label: "obstacles that walk like people (`crowd`)"}
  - id: ablation
    study: ablation
    scenario: dynamic
    title: "ablation: one lever of the defaults off (`dynamic`, 2M frames, 3 training seeds each)"
    note: Bold, a paired difference from the defaults that excludes 0 (95%).
    columns:
      - {metric: reward_per_step, label: reward / step}
      - {metric: contacts_per_1k, label: contacts / 1k}
      - {metric: safety_rate, label: safety rate}
      - {metric: reward_per_step, vs: defaults, label: reward vs the defaults}
      - {metric: contacts_per_1k, vs: defaults, label: contacts vs the defaults}
    rows:
      - {method: defaults, label: the defaults}
      - {method: paper_network, label: "the paper's network (`network=paper_linear`)"}
      - {method: unshaped, label: "no safety shaping (`shaping=none`)"}
      - {method: one_step, label: "1-step returns (`algo.n_step=1`)"}
      - {method: replay_ratio_1, label: "1 sample a frame, not 3 (`algo.updates_per_batch=4`)"}
      - {method: potential_field, label: tuned potential field}
      - {method: oracle, label: "*oracle (privileged)*", italic: true}
  - id: goal
    study: goal
    file: docs/results/README.md
    title: goal task (`qnav study study=goal`)
    bold_against: astar+dwa
    note: "Bold, a figure on which the method beats A* + DWA (paired, 95%). The goal brain: 3 training seeds of `experiment=goal_local`; the oracle is privileged (it plans on the simulator's state): an upper reference, not a robot method."
    columns:
      - {scenario: office_goal_static, metric: success_rate, label: "static: success"}
      - {scenario: office_goal_static, metric: collision_rate, label: collision}
      - {scenario: office_goal_static, metric: spl, label: SPL}
      - {scenario: office_goal_dynamic, metric: success_rate, label: "dynamic: success"}
      - {scenario: office_goal_dynamic, metric: collision_rate, label: collision}
      - {scenario: office_goal_dynamic, metric: spl, label: SPL}
    rows:
      - {method: goal_local, label: "goal brain on the waypoint (3 training seeds)"}
      - {method: goal_local+shield, label: "goal brain + shield (`planner.mode=shield`)"}
      - {method: goal_local+shield+map, label: "goal brain + shield + map (`planner.map_obstacles=true`)"}
      - {method: astar+dwa, label: "A* + DWA (`planner.mode=dwa`)"}
      - {method: astar+dwa+map, label: "A* + DWA + map"}
      - {method: potential_field+shield, label: potential field + shield}
      - {method: potential_field+waypoint, label: potential field on the waypoint}
      - {method: path_follow, label: "path following (`planner.mode=follow`)"}
      - {method: oracle, label: "*oracle (privileged)*", italic: true}
