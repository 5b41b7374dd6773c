# yaml-language-server: $schema=../orchestrator/matrix/matrix.schema.json
# Search, then confirm, at laptop scale on TwoRoom (issue 19): goal-INTACT's two NLL weights
# (goal and local) and plan-CEM's radius sigma0 by TPE, 12 trials two at a time on the two
# cores. A trial trains one cell (training seed 0, 2 epochs) and is scored by plan-CEM
# success on the validation pairs (inside the validation episodes; trials and confirmation
# train on the train split, so neither split is seen in training); the best two trials and
# the default are then confirmed under fresh training seeds 100 and 101 on the test pairs,
# with paired McNemar tests Holm-adjusted across the two candidates:
#   intact search matrices/laptop-search.yaml
# Timed in docs/results/laptop-search.md.
name: laptop-search
store: runs/laptop-search
executor:
  ray: {address: null}
tasks: [tworoom]
data: {seed: 0}
train:
  preset: laptop
  overrides: {epochs: 2}
  axes: {seed: [0], objective: [goal_intact]}
  resources: {cpus: 1}
eval:
  epochs: last
  protocol: [official]
  eval_seed: [0, 1, 42]
  episodes: 30
  planners: {plan_cem: {}}
  resources: {cpus: 1}
search:
  space:
    objective.goal_weight: {float: [0.01, 0.5], log: true}
    objective.local_weight: {float: [0.01, 0.5], log: true}
    planner.plan_cem.sigma0: {float: [0.05, 1.0], log: true}
  sampler: {name: tpe, seed: 0}
  trials: 12
  concurrency: 2
  objective: {planner: plan_cem}
  confirm: {top: 2, seeds: [100, 101]}
