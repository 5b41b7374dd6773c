# The matrix of the tutorial "Adding a job kind": the smoke preset's cells, and the
# `weights` kind's jobs on every epoch's checkpoint (tests/test_docs.py expands it).
name: weights-demo
tasks: [tworoom]
train:
  preset: smoke
  axes: {seed: [0, 1], objective: [lewm, goal_intact]}
eval:
  epochs: all
  eval_seed: [0]
  episodes: 2
  planners: {pure_cem: {samples: 16, iterations: 2, elites: 4}}
weights:
  epochs: all
  norms: [l2, max_abs]
