# yaml-language-server: $schema=../orchestrator/matrix/matrix.schema.json
# The paper's episode-disjoint anti-retrieval audit (appendix "Episode-Disjoint Anti-Retrieval
# Audit", tables `episode_disjoint` and `episode_disjoint_cells`): PushT cells trained on the
# manifest's train split only (80/10/10, as the paper's fixed 14,948 / 1,868 / 1,869
# manifest: normalisation and optimisation exclude the validation and test episodes),
# transition inverse against full goal intent x training seeds 3072, 3073, 3074, each scored
# by Direct on the same 100 test-only start-goal pairs per evaluation seed 0, 1, 42
# (`pair_source: test`), official protocol. The paired comparison:
#   intact results compare matrices/paper-episode-disjoint.yaml \
#     --a objective=goal_intact --b objective=inverse
# Meant for a GPU cluster (one GPU per training cell).
name: paper-episode-disjoint
store: runs/paper-episode-disjoint
tables:
  - "tab:episode_disjoint (Direct on held-out test episodes, pooled over 3 x 3 cells)"
  - "tab:episode_disjoint_cells (successes per training and evaluation seed)"
tasks: [pusht]
data: {seed: 0, resources: {cpus: 8}}
train:
  preset: paper
  split: train                  # validation and test episodes held out of training
  axes:
    seed: [3072, 3073, 3074]
    objective: [inverse, goal_intact]
  resources: {cpus: 8, gpus: 1}
eval:
  pair_source: [test]
  eval_seed: [0, 1, 42]
  episodes: 100
  planners:
    direct: {}
  resources: {cpus: 2, gpus: 0.25}
