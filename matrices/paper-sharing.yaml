# yaml-language-server: $schema=../orchestrator/matrix/matrix.schema.json
# The actor-sharing study (appendix tables `actor_sharing` and
# `actor_sharing_diagnostics`): matched PushT waypoint training with the two calls served by
# one network (the default), a condition-token network, a shared trunk with two heads, two
# parameter-matched independent networks, two full-size independent networks, and the
# waypoint-intent-only control; three training seeds, official Direct on seeds 0, 1, 42.
# Every training cell also logs the mechanism diagnostics (diag/*) at each epoch end.
name: paper-sharing
store: runs/paper-sharing
tables:
  - "tab:actor_sharing"
  - "tab:actor_sharing_diagnostics (with its analyze block)"
tasks: [pusht]
data: {seed: 0, resources: {cpus: 8}}
train:
  preset: paper
  variants:
    fully_shared: {base: waypoint_intact}
    condition_token: {base: waypoint_intact, actor_sharing: condition_token}
    two_outputs: {base: waypoint_intact, actor_sharing: two_outputs}
    independent_matched: {base: waypoint_intact, actor_sharing: independent_matched}
    independent_double: {base: waypoint_intact, actor_sharing: independent_double}
  axes:
    seed: [0, 42, 3072]
    objective: [waypoint_intent, fully_shared, condition_token, two_outputs,
                independent_matched, independent_double]
  resources: {cpus: 8, gpus: 1}
eval:
  protocol: [official]
  eval_seed: [0, 1, 42]
  episodes: 100
  planners: {direct: {}}
  resources: {cpus: 2, gpus: 0.25}
