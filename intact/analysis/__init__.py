"""Mechanism analyses of checkpoints (issue 18): the metrics (`metrics`) and the `analyze`
checkpoint kind that computes them per checkpoint and task (`kind`)."""
