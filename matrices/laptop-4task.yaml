# The laptop preset on all four tasks: single-task cells, LeWM and goal-INTACT x two training
# seeds; goal-INTACT evaluated with Direct, LeWM with pure CEM 300x30, and the random floor
# (on the goal-INTACT checkpoints; the random planner ignores the model), official protocol.
# 2,700 steps per cell (954 on Cube's 100 episodes), PushT 5,400: its Direct success was
# still rising at 2,700 (6.7 / 10.0 / 10.6 / 12.8% at epochs 3 / 5 / 7 / 9, training seeds 0
# and 42) while LeWM's CEM was not (5.0% at epoch 5, 3.3% at 9). Timed from a fresh store in
# the README, "All four tasks on a laptop".
name: laptop-4task
store: runs/laptop-4task
executor:
  ray: {address: null}
blocks:
  - tasks: [cube, reacher, tworoom]
  - tasks: [pusht]
    train: {overrides: {epochs: 18}}
data:
  seed: 0
  resources: {cpus: 2}          # rendering workers per dataset
train:
  preset: laptop
  overrides: {epochs: 9, max_steps_per_epoch: 300}   # 2,700 steps per cell (PushT's block: 18 epochs)
  axes:
    seed: [0, 42]
    objective: [lewm, goal_intact]
  resources: {cpus: 1}
eval:
  epochs: last
  protocol: [official]
  eval_seed: [0, 1, 42]
  episodes: 30
  planners:
    direct: {}
    pure_cem: {samples: 300, iterations: 30, elites: 30}
    random: {}
  except:
    - {objective: lewm, planner: [direct, random]}
    - {objective: goal_intact, planner: pure_cem}
  resources: {cpus: 1}
