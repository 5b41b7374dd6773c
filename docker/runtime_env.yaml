# The runtime environment of `ray job submit` against a cluster running the project's
# image: the submitted working directory (this repository, without stores and caches)
# shadows the image's copy, so the job runs the code you submit.
#   ray job submit --address http://HEAD:8265 --runtime-env docker/runtime_env.yaml \
#     -- intact run matrices/paper-factorial.yaml --no-progress
working_dir: .
excludes:
  - .git
  - .venv
  - runs
  - docs
  - "**/__pycache__"
env_vars:
  MUJOCO_GL: egl
  RAY_USAGE_STATS_ENABLED: "0"
  MLFLOW_DISABLE_TELEMETRY: "true"
