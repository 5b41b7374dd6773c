# yaml-language-server: $schema=../orchestrator/matrix/matrix.schema.json
# The actor-sharing study at laptop scale on TwoRoom (where the laptop preset learns; the
# paper's study is PushT, matrices/paper-sharing.yaml): waypoint training with the two calls
# in one network, a condition token, two heads on a shared trunk, two parameter-matched or
# two full independent networks, and the waypoint-intent-only control; training seeds 0 and
# 42, 3 epochs; official Direct on evaluation seeds 0, 1, 42 x 50 episodes. The training
# metrics carry the sharing diagnostics (diag/*). About 20 minutes on 2 cores.
name: laptop-sharing
store: runs/laptop-sharing
executor:
  ray: {address: null}
tasks: [tworoom]
data: {seed: 0}
train:
  preset: laptop
  overrides: {epochs: 3}
  variants:
    fully_shared: {base: waypoint_intact}
    condition_token: {base: waypoint_intact, actor_sharing: condition_token}
    two_outputs: {base: waypoint_intact, actor_sharing: two_outputs}
    independent_matched: {base: waypoint_intact, actor_sharing: independent_matched}
    independent_double: {base: waypoint_intact, actor_sharing: independent_double}
  axes:
    seed: [0, 42]
    objective: [waypoint_intent, fully_shared, condition_token, two_outputs,
                independent_matched, independent_double]
  resources: {cpus: 1}
eval:
  epochs: last
  protocol: [official]
  eval_seed: [0, 1, 42]
  episodes: 50
  planners: {direct: {}}
  resources: {cpus: 1}
