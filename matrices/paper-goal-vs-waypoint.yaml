# The single-task study of the intent coordinate: waypoint INTACT against goal-displacement
# INTACT, one task-specific model per task (paper preset: one epoch, batch 256) x training
# seeds 0, 42, 3072, Direct and pure CEM 300x30 on evaluation seeds 0, 1, 42. Waypoint INTACT
# trains with SIGReg 0.03 as the paper's row does (table `single_chain`: "Waypoint INTACT,
# SIGReg 0.03"), goal INTACT with the single-task 0.02.
name: paper-goal-vs-waypoint
store: runs/paper-goal-vs-waypoint
tasks: [pusht, cube, reacher, tworoom]
data: {seed: 0, resources: {cpus: 8}}
train:
  preset: paper
  objective_overrides:
    waypoint_intact: {sigreg_weight: 0.03}
  axes:
    seed: [0, 42, 3072]
    objective: [waypoint_intact, goal_intact]
  resources: {cpus: 8, gpus: 1}
eval:
  protocol: [official]
  eval_seed: [0, 1, 42]
  episodes: 100
  planners:
    direct: {}
    pure_cem: {samples: 300, iterations: 30, elites: 30}
  resources: {cpus: 2, gpus: 0.25}
