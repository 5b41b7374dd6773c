# The paper's controlled multitask factorial (section "Multi-Task Protocol", table
# `multitask_e5`): one shared ViT-Tiny/14 encoder over the four tasks, six objective cells x
# training seeds 0, 42, 3072, evaluated at every epoch E1-E5 with Direct where an actor
# exists and actor-disabled pure CEM 300x30 for every cell, on evaluation seeds 0, 1, 42 x
# 100 episodes, official protocol. Meant for a GPU cluster (one GPU per training cell).
name: paper-factorial
store: runs/paper-factorial
executor:
  ray: {address: null}          # a cluster: --address ray://head:10001 (README)
tasks: [pusht, cube, reacher, tworoom]
data:
  seed: 0
  resources: {cpus: 8}
train:
  preset: paper-multitask       # batch 256 per task, constant lr 5e-4, SIGReg 0.03, 5 epochs
  axes:
    seed: [0, 42, 3072]
    objective: [lewm, inverse, waypoint_intent, goal_intent, waypoint_intact, goal_intact]
  resources: {cpus: 8, gpus: 1}
eval:
  epochs: all
  protocol: [official]
  eval_seed: [0, 1, 42]
  episodes: 100
  planners:
    direct: {}
    pure_cem: {samples: 300, iterations: 30, elites: 30}
  except:
    - {objective: lewm, planner: direct}      # LeWM has no actor
  resources: {cpus: 2, gpus: 0.25}
# The mechanism analyses of every checkpoint E1-E5 (section "Multi-Task Protocol", appendix
# "Exploratory Diagnostic Definitions and Correlations"): latent geometry, frozen probes, the
# actor diagnostics and the predicted-expert action-family relations on 64 fixed test
# sequences per task (`intact/analysis/kind.py`); LeWM and inverse-only cells get geometry
# and probes only where they have no INTACT Predictor.
analyze:
  epochs: all
  families: [geometry, probes, actor, family]
  windows: 64
  resources: {cpus: 2, gpus: 0.25}
