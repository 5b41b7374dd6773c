# yaml-language-server: $schema=../orchestrator/matrix/matrix.schema.json
# The paper's controlled multitask factorial (section "Multi-Task Protocol", table
# `multitask_e5`): one shared ViT-Tiny/14 encoder over the four tasks, six objective cells x
# training seeds 0, 42, 3072, evaluated at every epoch E1-E5 with Direct where an actor
# exists, actor-disabled pure CEM 300x30 for every cell and Guarded A 128x3 for the
# actor-equipped cells ("At each epoch we run native Direct inference where available,
# actor-disabled pure CEM 300x30, Guarded A for actor-equipped cells"), on evaluation seeds
# 0, 1, 42 x 100 episodes, official protocol; at E5 also CLEAR Moderate with each cell's
# native interface (table `multitask_inference_decomp` panel c: Direct, or pure CEM for
# LeWM). Meant for a GPU cluster (one GPU per training cell).
name: paper-factorial
store: runs/paper-factorial
tables:
  - "tab:multitask_e5 (controlled E5 result: Direct, pure CEM, Guarded A)"
  - "tab:multitask_core (the same at E1)"
  - "tab:multitask_inference_decomp (E5: pure CEM, Guarded A, CLEAR Moderate)"
  - "tab:multitask_theory_evidence, tab:metric_correlations (with its analyze block)"
executor:
  ray: {address: null}          # a cluster: --address ray://head:10001 (docs/guides/cluster.md)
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
  protocol: [official, moderate]
  eval_seed: [0, 1, 42]
  episodes: 100
  planners:
    direct: {}
    pure_cem: {samples: 300, iterations: 30, elites: 30}
    guarded_a: {planner: guarded, variant: A}  # K128-I3: 384 sampled per solve
  except:
    - {objective: lewm, planner: [direct, guarded_a]}   # LeWM has no actor
    - {protocol: moderate, epoch: [1, 2, 3, 4]}          # CLEAR Moderate at E5 only
    - {protocol: moderate, planner: guarded_a}           # ... with the native interface
    - {protocol: moderate, planner: pure_cem,
       objective: [inverse, waypoint_intent, goal_intent, waypoint_intact, goal_intact]}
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
