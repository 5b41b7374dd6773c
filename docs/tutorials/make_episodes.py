"""Two methods evaluated elsewhere, as one row per episode (synthetic, seeded)."""

import csv
import random

rng = random.Random(0)
rows = []
for objective, planner, rate in [("mine", "direct", 0.8), ("baseline", "cem", 0.5)]:
    for train_seed in (0, 1):
        for eval_seed in (0, 1, 2):
            for episode in range(20):
                rows.append(
                    {
                        "task": "tworoom",
                        "objective": objective,
                        "train_seed": train_seed,
                        "epoch": 1,
                        "planner": planner,
                        "protocol": "official",
                        "eval_seed": eval_seed,
                        "episode": episode,
                        "start_id": episode * 10,
                        "goal_id": episode * 10 + 25,
                        "success": int(rng.random() < rate),
                        "steps": rng.randint(5, 50),
                        "final_distance": rng.random(),
                        "planning_ms": rng.random() * 10,
                        "candidates": 0,
                        "cost_calls": 0,
                        "checkpoint_sha256": f"ck-{objective}-{train_seed}",
                        "dataset_sha256": "d",
                        "manifest_sha256": "m",
                        "code_version": "mine",
                    }
                )
with open("episodes.csv", "w", newline="") as f:
    writer = csv.DictWriter(f, fieldnames=list(rows[0]))  # the record columns
    writer.writeheader()
    writer.writerows(rows)
