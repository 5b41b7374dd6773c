"""The science: tasks, experts, datasets, models, objectives, training, planners, evaluation.

Nothing here knows of Ray, YAML matrices or MLflow; every job is a plain function. Importing
the package registers the tasks with gymnasium (`gymnasium.make("intact/TwoRoom-v0")`) by
name only, so it stays cheap: no simulator is imported until a task is used."""

import intact.tasks  # noqa: F401  (registers the gymnasium ids)
