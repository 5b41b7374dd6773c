# yaml-language-server: $schema=../orchestrator/matrix/matrix.schema.json
# The laptop preset on all four tasks: single-task cells, LeWM and goal-INTACT x two training
# seeds; goal-INTACT evaluated with Direct, LeWM with pure CEM 300x30, and the random floor
# (on the goal-INTACT checkpoints; the random planner ignores the model), official protocol.
# Cells train on every episode (train.split: all, the default, as the paper's headline
# cells). Steps per cell: Cube and Reacher 9 epochs (Cube's 200 episodes, Reacher 2,700
# capped steps); TwoRoom 7 epochs (the demo's budget); PushT 12 epochs (3,600 steps) on 8 px
# patches (16 tokens of its 32 px frames, not 4). The PushT patch, the Cube episode count and
# these epochs were chosen on validation pairs (cells trained on the train split, scored on
# pairs inside the validation episodes: `benchmarks.preset_probe`), never on the pairs this
# matrix reports, and so were Reacher's goal-INTACT actor weights (10x the paper's, in its
# block below): docs/results/presets.md.
name: laptop-4task
store: runs/laptop-4task
executor:
  ray: {address: null}
blocks:
  - tasks: [cube]
  - tasks: [reacher]
    # goal-INTACT's two actor calls weighted 10x on Reacher (local 1.0, goal 0.5): chosen on
    # validation pairs (docs/results/presets.md), LeWM (no actor) unchanged
    train: {objective_overrides: {goal_intact: {local_weight: 1.0, goal_weight: 0.5}}}
  - tasks: [tworoom]
    train: {overrides: {epochs: 7}}
  - tasks: [pusht]
    train: {overrides: {epochs: 12}, model: {patch: 8}}
data:
  seed: 0
  resources: {cpus: 2}          # rendering workers per dataset
train:
  preset: laptop
  overrides: {epochs: 9, max_steps_per_epoch: 300}   # 2,700 steps per cell (blocks above: their own epochs)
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
