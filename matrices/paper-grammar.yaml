# yaml-language-server: $schema=../orchestrator/matrix/matrix.schema.json
# The intent-coordinate grammar (appendix table `intent_grammar`), PushT, three seeds,
# official Direct. The waypoint cells default to the paper's endpoint grammar A, so A-D and G
# spell out their main condition; E and F are goal INTACT (displacement main condition).
# Main condition / interaction slot of the actor's input [z; main; inter; A]:
#   A  q_t = z + m_wp     z * q_t          B  q_t      omitted        G  q_t      z * (q_t - z)
#   C  m_wp = q_t - z     z * m_wp         D  m_wp     omitted
#   E  z_g - z            z * (z_g - z)    F  z_g - z  omitted
name: paper-grammar
store: runs/paper-grammar
tables:
  - "tab:intent_grammar (PushT intent-coordinate grammar)"
tasks: [pusht]
data: {seed: 0, resources: {cpus: 8}}
train:
  preset: paper
  variants:
    grammar_a: {base: waypoint_intact, actor_condition: endpoint, actor_interaction: matched}
    grammar_b: {base: waypoint_intact, actor_condition: endpoint, actor_interaction: omitted}
    grammar_g: {base: waypoint_intact, actor_condition: endpoint, actor_interaction: centred}
    grammar_c: {base: waypoint_intact, actor_condition: displacement, actor_interaction: matched}
    grammar_d: {base: waypoint_intact, actor_condition: displacement, actor_interaction: omitted}
    grammar_e: {base: goal_intact}
    grammar_f: {base: goal_intact, actor_interaction: omitted}
  axes:
    seed: [0, 42, 3072]
    objective: [grammar_a, grammar_b, grammar_g, grammar_c, grammar_d, grammar_e, grammar_f]
  resources: {cpus: 8, gpus: 1}
eval:
  protocol: [official]
  eval_seed: [0, 1, 42]
  episodes: 100
  planners: {direct: {}}
  resources: {cpus: 2, gpus: 0.25}
