"""Mechanism analyses of checkpoints (issue 18): the metrics (`metrics`), the `analyze`
checkpoint kind that declares them per checkpoint and task (`kind`, free of torch so that
reading a matrix stays cheap) and the computation its jobs run (`measure`)."""
