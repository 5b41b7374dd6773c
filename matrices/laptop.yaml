# TwoRoom on a 2-core laptop: LeWM and goal-INTACT x two training seeds, evaluated with
# Direct, pure CEM 300x30 and the random floor on three evaluation seeds.
name: laptop
store: runs/laptop
executor:
  ray: {address: null}          # null = a local Ray on 127.0.0.1 with this machine's CPUs
tasks: [tworoom]
data: {seed: 0}
train:
  preset: laptop
  overrides: {epochs: 3}        # the demo's budget: 3 of the preset's 8 epochs (README)
  axes:
    seed: [0, 42]
    objective: [lewm, goal_intact]
  resources: {cpus: 1}
eval:
  epochs: last
  protocol: [official]
  eval_seed: [0, 1, 42]
  episodes: 50
  planners:
    direct: {}
    pure_cem: {samples: 300, iterations: 30, elites: 30}
    random: {}
  except:
    - {objective: lewm, planner: direct}      # LeWM has no actor to use
  resources: {cpus: 1}
