# yaml-language-server: $schema=../orchestrator/matrix/matrix.schema.json
# The single-task study of the intent coordinate: waypoint INTACT against goal-displacement
# INTACT, one task-specific model per task (paper preset: one epoch, batch 256) x training
# seeds 0, 42, 3072, on evaluation seeds 0, 1, 42: the landscape's four inference rows for
# each (Direct, pure CEM 300x30, actor-on CEM 300x30, Guarded A 128x3), and for goal INTACT
# the same under CLEAR Moderate but actor-on CEM (table `clear_main`). Waypoint INTACT
# trains with SIGReg 0.03 as the paper's row does (table `single_chain`: "Waypoint INTACT,
# SIGReg 0.03"), goal INTACT with the single-task 0.02.
name: paper-goal-vs-waypoint
store: runs/paper-goal-vs-waypoint
tables:
  - "tab:published_landscape / tab:single_direct (the matched task-specific INTACT block)"
  - "tab:clear_main (official against CLEAR Moderate, goal INTACT)"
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
  protocol: [official, moderate]
  eval_seed: [0, 1, 42]
  episodes: 100
  planners:
    direct: {}
    pure_cem: {samples: 300, iterations: 30, elites: 30}
    actor_cem: {samples: 300, iterations: 30, elites: 30}   # actor-on CEM
    guarded_a: {planner: guarded, variant: A}               # K128-I3: 384 sampled per solve
  except:
    - {protocol: moderate, objective: waypoint_intact}
    - {protocol: moderate, planner: actor_cem}
  resources: {cpus: 2, gpus: 0.25}
