# yaml-language-server: $schema=../orchestrator/matrix/matrix.schema.json
# laptop-4task.yaml with a decide: block (issue 29): its evaluation seeds as three rungs, and
# goal-INTACT Direct tested against LeWM pure CEM and against the random floor on each task
# after every rung, at a family-wise alpha of 0.05 (O'Brien-Fleming-type spending over the
# exact McNemar test, Bonferroni over the 8 comparisons: results/sequential.py). A rung runs
# only the evaluations of the comparisons still open. The same jobs as laptop-4task.yaml
# (the same ids): on its store this runs nothing new, and `intact results decide` replays the
# rule on any finished store of it.
include: laptop-4task.yaml
name: laptop-4task-decide
store: runs/laptop-4task
decide:
  alpha: 0.05
  rungs: [[0], [1], [42]]
  comparisons:
    direct_vs_cem:
      a: {objective: goal_intact, planner: direct}
      b: {objective: lewm, planner: pure_cem}
      per_task: true
    direct_vs_random:
      a: {planner: direct}
      b: {planner: random}
      per_task: true
