# yaml-language-server: $schema=../orchestrator/matrix/matrix.schema.json
# The mechanism analyses (issue 18) of the four-task laptop checkpoints: the cells and
# evaluations of laptop-4task.yaml, included as they are (the same store and the same job
# ids, so nothing trains or evaluates again once that matrix has run), plus the `analyze`
# jobs on the checkpoint each cell is evaluated at. `intact results analysis` tabulates them;
# `intact results correlate ... --metrics analyze` correlates them with Direct success.
include: laptop-4task.yaml
name: laptop-4task-analysis
analyze:
  epochs: last
  families: [geometry, probes, actor, family]
  resources: {cpus: 1}
