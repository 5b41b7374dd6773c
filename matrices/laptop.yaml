# yaml-language-server: $schema=../orchestrator/matrix/matrix.schema.json
# TwoRoom on a 2-core laptop: LeWM and goal-INTACT x two training seeds; goal-INTACT
# evaluated with Direct and the random floor (on its checkpoints; the random planner ignores
# the model), LeWM with pure CEM 300x30, on three evaluation seeds x 50 episodes.
name: laptop
store: runs/laptop
executor:
  ray: {address: null}          # null = a local Ray on 127.0.0.1 with this machine's CPUs
tasks: [tworoom]
data: {seed: 0}
train:
  preset: laptop
  overrides: {epochs: 7}        # 7 of the preset's 8 epochs (docs/results/laptop.md)
  axes:
    seed: [0, 42]
    objective: [lewm, goal_intact]
  resources: {cpus: 1}
eval:
  epochs: last
  protocol: [official]
  eval_seed: [0, 1, 42]
  episodes: 50
  episodes_per_job: 25         # two jobs per evaluation: no CEM job alone at the end
  planners:
    direct: {}
    pure_cem: {samples: 300, iterations: 30, elites: 30}
    random: {}
  except:
    - {objective: lewm, planner: [direct, random]}   # LeWM has no actor; random ignores the model
    - {objective: goal_intact, planner: pure_cem}    # the budget: 6 CEM 300x30 jobs, not 12
  resources: {cpus: 1}
