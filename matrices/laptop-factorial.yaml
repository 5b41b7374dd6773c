# yaml-language-server: $schema=../orchestrator/matrix/matrix.schema.json
# The multitask factorial at laptop scale: one encoder shared by the four tasks
# (laptop-multitask preset: 3 epochs x 300 steps of 32 windows per task), the six objective
# cells x training seed 0; Direct where an actor exists and pure CEM 300x30 for every cell,
# evaluation seed 0 x 20 episodes, official protocol. About 35 min on 2 cores (docs/results).
name: laptop-factorial
store: runs/laptop-factorial
executor:
  ray: {address: null}
tasks: [pusht, cube, reacher, tworoom]
data:
  seed: 0
  resources: {cpus: 2}          # rendering workers per dataset
train:
  preset: laptop-multitask
  axes:
    seed: [0]
    objective: [lewm, inverse, waypoint_intent, goal_intent, waypoint_intact, goal_intact]
  resources: {cpus: 1}
eval:
  epochs: last
  protocol: [official]
  eval_seed: [0]
  episodes: 20
  planners:
    direct: {}
    pure_cem: {samples: 300, iterations: 30, elites: 30}
  except:
    - {objective: lewm, planner: direct}
  resources: {cpus: 1}
