"""The science: tasks, experts, datasets, models, objectives, training, planners, evaluation.

Nothing here knows of Ray, YAML matrices or MLflow; every job is a plain function."""
