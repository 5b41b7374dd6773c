# yaml-language-server: $schema=../orchestrator/matrix/matrix.schema.json
# Single-task controls of appendix `design_selection`, PushT, three training seeds, official
# Direct: the goal branch (joint goal-intent gradients; the whole branch detached, a
# negative control), Bernoulli endpoints (one endpoint per transition, p = 1/3 =
# goal / (local + goal)), the waypoint SIGReg sweep 0.02 / 0.03 / 0.04 / 0.09 and a
# forward-weight sweep around the default 1.0.
name: paper-controls
store: runs/paper-controls
tables:
  - "app:design_selection controls (goal branch, Bernoulli endpoints, SIGReg and forward-weight sweeps)"
tasks: [pusht]
data: {seed: 0, resources: {cpus: 8}}
train:
  preset: paper
  variants:
    goal_joint: {base: goal_intact, goal_branch: joint}
    goal_detached: {base: goal_intact, goal_branch: detached}
    bernoulli_endpoint: {base: goal_intact, endpoint_p: 0.3333}
    waypoint_sig003: {base: waypoint_intact, sigreg_weight: 0.03}
    waypoint_sig004: {base: waypoint_intact, sigreg_weight: 0.04}
    waypoint_sig009: {base: waypoint_intact, sigreg_weight: 0.09}
    forward_half: {base: goal_intact, forward_weight: 0.5}
    forward_double: {base: goal_intact, forward_weight: 2.0}
  axes:
    seed: [0, 42, 3072]
    objective: [goal_intact, goal_joint, goal_detached, bernoulli_endpoint, waypoint_intact,
                waypoint_sig003, waypoint_sig004, waypoint_sig009, forward_half, forward_double]
  resources: {cpus: 8, gpus: 1}
eval:
  protocol: [official]
  eval_seed: [0, 1, 42]
  episodes: 100
  planners: {direct: {}}
  resources: {cpus: 2, gpus: 0.25}
