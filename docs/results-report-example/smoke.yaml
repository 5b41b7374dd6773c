# The matrix behind the example report: the smoke preset (a tiny model on 24 TwoRoom
# episodes, 2 epochs of 3 steps; it learns nothing) through the whole pipeline in minutes,
# so the report shows real records with real fingerprints, not meaningful success rates.
name: results-example
store: runs/results-example
executor: {ray: {address: null}}
tracking: {enabled: false}
tasks: [tworoom]
data: {seed: 0}
train:
  preset: smoke
  axes: {seed: [0, 1, 2], objective: [lewm, goal_intact]}
eval:
  epochs: all
  protocol: [official]
  eval_seed: [0, 1, 42]
  episodes: 6
  planners:
    direct: {}
    pure_cem: {samples: 30, iterations: 3, elites: 5}
    random: {}
  except:
    - {objective: lewm, planner: direct}
