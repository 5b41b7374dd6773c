# The laptop preset on all four tasks: single-task cells, LeWM and goal-INTACT x two training
# seeds; goal-INTACT evaluated with Direct, LeWM with pure CEM 300x30, and the random floor
# (on the goal-INTACT checkpoints; the random planner ignores the model), official protocol.
# Steps per cell, tuned per task within the 90-minute budget: Cube and Reacher 9 epochs
# (954 steps on Cube's 100 episodes, 2,700 on Reacher); TwoRoom 7 epochs (2,100 steps: the
# demo's budget, 87% Direct there); PushT 12 epochs (3,600 steps) on 8 px patches (16 tokens
# of its 32 px frames, not 4): with 16 px patches LeWM CEM rose with training as fast as
# Direct (margin +9.4 at 2,700 steps, +6.1 at 7,200); with 8 px patches one probe gave Direct
# 16.67% against LeWM CEM 3.33% at 3,600 steps, training seed 0 (`benchmarks.preset_probe
# --model patch=8 --train epochs=12 max_steps_per_epoch=300 --planners direct|pure_cem`),
# 687 s a cell. Timed from a fresh store in the README, "All four tasks on a laptop".
name: laptop-4task
store: runs/laptop-4task
executor:
  ray: {address: null}
blocks:
  - tasks: [cube, reacher]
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
