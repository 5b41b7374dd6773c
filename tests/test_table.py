import pytest

from intact.spine import success_table


def _rec(obj, seed, es, success):
    return {
        "objective": obj,
        "planner": "direct",
        "train_seed": seed,
        "eval_seed": es,
        "success": success,
    }


def test_eval_seeds_averaged_within_checkpoint_then_over_training_seeds():
    # seed 0: eval seed 0 has 1/1, eval seed 1 has 0/3 -> checkpoint mean 0.5 (pooled: 0.25)
    # seed 1: 2/2 at eval seed 0 -> 1.0
    recs = [_rec("g", 0, 0, True)] + [_rec("g", 0, 1, False)] * 3 + [_rec("g", 1, 0, True)] * 2
    (row,) = success_table(recs)
    assert row["per_seed"] == [50.0, 100.0]
    assert row["success_mean"] == pytest.approx(75.0)
    assert row["success_std"] == pytest.approx(35.3553, rel=1e-4)  # sample std of 50, 100
