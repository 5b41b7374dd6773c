"""The mechanism metrics on inputs whose values are known by hand or by construction, and the
`analyze` kind end to end on the smoke preset (issue 18)."""

from __future__ import annotations

import math
import re
import textwrap

import numpy as np
import pytest
import torch

from intact.analysis import metrics as M

RNG = np.random.default_rng(0)


def test_effective_rank_counts_the_dimensions_a_cloud_uses():
    iso = RNG.standard_normal((20_000, 8))
    assert M.effective_rank(iso) == pytest.approx(8, abs=0.05)
    line = np.outer(RNG.standard_normal(500), RNG.standard_normal(8))
    assert M.effective_rank(line) == pytest.approx(1, abs=1e-6)
    two = np.zeros((4000, 5))
    two[:, :2] = RNG.standard_normal((4000, 2))  # two equal variances: exp(log 2)
    assert M.effective_rank(two) == pytest.approx(2, abs=0.05)


def test_a_k_dimensional_gaussian_has_rank_k_and_a_collapsed_cloud_a_low_srs():
    for k in (1, 3, 7):
        z = RNG.standard_normal((20_000, k)) @ np.linalg.qr(RNG.standard_normal((12, 12)))[0][:k]
        assert M.effective_rank(z) == pytest.approx(k, abs=0.05)
    shell = M.geometry(RNG.standard_normal((8000, 12)))["srs"]
    collapsed = M.geometry(np.outer(RNG.standard_normal(8000), np.ones(12)))
    assert shell > 95 and collapsed["srs"] < 35 and collapsed["s_rank"] < 0.1


def test_knn_overlap_of_a_shuffled_set_is_chance_and_a_blind_actor_has_no_g_sep():
    x = RNG.standard_normal((300, 3))
    shuffled = x[RNG.permutation(300)]  # the same points, paired with other samples
    assert M.knn_overlap(x, shuffled, k=6) < 3 * 6 / 299
    mu, sd = RNG.standard_normal((50, 10)), np.exp(RNG.standard_normal((50, 10)))
    assert M.g_sep(mu, sd, mu.copy(), sd.copy()) == 0  # its condition changes nothing


def test_task_purity_is_one_for_separate_tasks_and_chance_for_mixed_ones():
    a, b = RNG.standard_normal((200, 4)), RNG.standard_normal((200, 4))
    labels = np.array(["a"] * 200 + ["b"] * 200)
    apart = np.vstack([a, b + 50.0])  # two clouds far apart
    assert M.task_purity(apart, labels, "a", k=10) == 1
    assert M.task_purity(apart, labels, "b", k=10) == 1
    mixed = np.vstack([a, b])  # one distribution: neighbours of either task by chance
    assert M.task_purity(mixed, labels, "a", k=10) == pytest.approx(0.5, abs=0.06)
    three = np.vstack([a, b, RNG.standard_normal((200, 4))])
    labels3 = np.array(["a"] * 200 + ["b"] * 200 + ["c"] * 200)
    assert M.task_purity(three, labels3, "c", k=10) == pytest.approx(1 / 3, abs=0.05)
    with pytest.raises(ValueError, match="no sample of 'd'"):
        M.task_purity(apart, labels, "d")


def test_chi_cv_matches_sampled_chi_radii():
    for k in (2, 5, 16.5):
        r = np.sqrt(RNG.chisquare(k, 400_000))
        assert M.chi_cv(k) == pytest.approx(r.std() / r.mean(), rel=0.01)


def test_geometry_of_an_isotropic_gaussian_is_a_full_shell():
    g = M.geometry(RNG.standard_normal((8000, 16)))
    assert g["s_rank"] == pytest.approx(1, abs=0.01)
    assert g["s_shell"] > 0.95 and g["srs"] > 97
    assert abs(g["mean_cosine"]) < 0.01 and g["per_dim_std"] == pytest.approx(1, abs=0.02)
    assert g["collapsed_fraction"] == 0
    dead = RNG.standard_normal((2000, 16))
    dead[:, 3] = 0.5  # a constant dimension
    assert M.geometry(dead)["collapsed_fraction"] == pytest.approx(1 / 16)
    shifted = M.geometry(RNG.standard_normal((2000, 16)) + 10)  # all samples point one way
    assert shifted["mean_cosine"] > 0.9


def test_r2_and_the_frozen_probe():
    y = RNG.standard_normal((300, 2))
    assert M.r2_score(y, y) == 1.0
    assert M.r2_score(np.repeat(y.mean(0, keepdims=True), 300, 0), y) == pytest.approx(0)
    x = RNG.standard_normal((600, 6))
    w = RNG.standard_normal((6, 3))
    target = x @ w + 0.01 * RNG.standard_normal((600, 3))
    assert M.ridge_probe(x[:400], target[:400], x[400:], target[400:]) > 0.99
    noise = RNG.standard_normal((600, 3))
    assert M.ridge_probe(x[:400], noise[:400], x[400:], noise[400:]) < 0.05
    with pytest.raises(ValueError, match="constant"):
        M.r2_score(y, np.ones((300, 2)))


def test_cka_and_knn_overlap_see_the_same_geometry_through_a_rotation():
    x = RNG.standard_normal((200, 4))
    q, _ = np.linalg.qr(RNG.standard_normal((4, 4)))
    assert M.linear_cka(x, 3 * x @ q) == pytest.approx(1)
    assert M.knn_overlap(x, 3 * x @ q, k=5) == pytest.approx(1)
    other = RNG.standard_normal((200, 4))
    assert M.linear_cka(x, other) < 0.1
    assert M.knn_overlap(x, other, k=5) < 0.15  # chance: 5 / 199
    with pytest.raises(ValueError, match="k must be"):
        M.knn_overlap(x, x, k=200)


def test_g_sep_kl_and_nll_by_hand():
    one, zero = np.ones((3, 2)), np.zeros((3, 2))
    assert M.g_sep(one, one, zero, one) == pytest.approx(1.0)  # shift 1, variance 1
    assert M.g_sep(one, 2 * one, one, 2 * one) == 0
    assert M.symmetric_kl(zero, one, zero, one) == 0
    assert M.symmetric_kl(zero, one, one, one) == pytest.approx(2 * 0.5 * 2)  # 2 dims
    from intact.models.actor import gaussian_nll

    mu, sd, t = RNG.standard_normal((3, 10, 4))
    sd = np.exp(sd / 3)
    want = float(gaussian_nll(*(torch.from_numpy(a) for a in (mu, np.log(sd), t))))
    assert M.gaussian_nll(mu, sd, t) == pytest.approx(want)
    assert M.gaussian_nll(zero, one, zero) == pytest.approx(0.5 * math.log(2 * math.pi))


MATRIX = """\
name: analyze
store: {store}
tasks: [tworoom]
train:
  preset: smoke
  axes: {{seed: [0], objective: [lewm, goal_intact]}}
eval:
  epochs: all
  eval_seed: [0]
  episodes: 2
  planners: {{pure_cem: {{samples: 8, iterations: 1, elites: 2}}}}
analyze:
  epochs: all
  windows: 8
  rows: 64
  probe_rows: 80
  knn: 3
"""


def test_the_analyze_kind_runs_every_family_on_every_checkpoint(tmp_path):
    from intact.provenance import code_identity
    from orchestrator.executors.serial import run_matrix
    from orchestrator.matrix.load import load_matrix
    from orchestrator.store import Store

    path = tmp_path / "m.yaml"
    path.write_text(MATRIX.format(store=tmp_path / "a"))
    loaded = load_matrix(path)
    rep = run_matrix(loaded, Store(tmp_path / "a"), code=code_identity())
    assert rep.ran["analyze"] == 4 and not rep.failed  # 2 cells x 2 epochs
    rows = Store(tmp_path / "a").read_rows("analyze").to_pylist()
    got = {(r["epoch"], r["family"], r["metric"]) for r in rows}
    per_checkpoint = {r["job_id"]: set() for r in rows}
    for r in rows:
        per_checkpoint[r["job_id"]].add(r["family"])
        assert math.isfinite(r["value"]), r
    families = sorted(sorted(f) for f in per_checkpoint.values())
    # LeWM has no INTACT Predictor: geometry and probes only, as the paper excludes it
    assert (
        families == [["actor", "family", "geometry", "probes"]] * 2 + [["geometry", "probes"]] * 2
    )
    assert {(1, "geometry", "srs"), (2, "actor", "g_sep"), (2, "family", "cka")} <= got
    # the rows carry their checkpoint's identity, and join the records per checkpoint
    assert {r["objective"] for r in rows} == {"lewm", "goal_intact"}
    assert {r["train_seed"] for r in rows} == {0} and all(r["checkpoint_sha256"] for r in rows)
    # every row marks its cell's place in the paper's headline cohort: LeWM is out
    assert {(r["objective"], r["cohort_headline"]) for r in rows} == {
        ("lewm", False), ("goal_intact", True),
    }  # fmt: skip
    from typer.testing import CliRunner

    from cli.main import app

    res = CliRunner().invoke(app, [
        "results", "correlate", str(path), "--metrics", "analyze", "--metric",
        "geometry.effective_rank", "--target", "final_distance", "--boot", "50",
    ])  # fmt: skip
    assert res.exit_code == 0, res.output
    # 4 checkpoints (2 cells x 2 epochs) in 1 task group
    assert re.search(r"geometry\.effective_rank\s+final_distance\s+4\s+1\s", res.output), res.output
    table = CliRunner().invoke(app, ["results", "analysis", str(path), "--format", "csv"])
    assert table.exit_code == 0, table.output
    lines = table.output.splitlines()
    assert lines[0] == "objective,metric,tworoom"
    assert any(x.startswith("goal_intact,actor.g_sep,") for x in lines)
    assert not any(x.startswith("lewm,actor.") for x in lines)  # no actor, no actor rows
    assert any(x.startswith("lewm,geometry.effective_rank,") and "±" not in x for x in lines)
    bad = CliRunner().invoke(app, ["results", "analysis", str(path), "--metric", "vibes.x"])
    assert bad.exit_code == 2 and "no analysis metric vibes.x" in bad.output
    res = CliRunner().invoke(app, ["results", "correlate", str(path), "--metrics", "nope",
                                   "--metric", "x"])  # fmt: skip
    assert res.exit_code == 2 and "no checkpoint kind of that name" in res.output
    # one job id, one set of numbers: a second store computes the same rows
    run_matrix(loaded, Store(tmp_path / "b"), code=code_identity())
    again = Store(tmp_path / "b").read_rows("analyze").to_pylist()
    key = lambda r: (r["job_id"], r["family"], r["metric"])  # noqa: E731
    assert sorted((key(r), r["value"]) for r in again) == sorted((key(r), r["value"]) for r in rows)


def test_the_headline_cohort_is_the_cells_whose_transitions_make_both_calls_to_one_actor():
    """The paper's rule for its 45-checkpoint audit: intent-only, inverse-only and LeWM cells
    are out, as are variants whose transitions do not evaluate both likelihoods through the
    same actor (Bernoulli endpoints, independent actors)."""
    from intact.analysis.measure import headline_cohort
    from intact.cells import CELLS, get_objective

    marked = {name for name, o in CELLS.items() if headline_cohort(o.to_dict())}
    assert marked == {"waypoint_intact", "goal_intact"}
    full = get_objective("goal_intact")
    assert not headline_cohort(full.with_overrides(endpoint_p=0.5).to_dict())
    assert not headline_cohort(full.with_overrides(actor_sharing="independent_double").to_dict())
    assert headline_cohort(full.with_overrides(goal_branch="joint").to_dict())


def test_a_bad_analyze_block_is_refused_with_its_lines(tmp_path):
    from orchestrator.matrix.load import load_matrix
    from orchestrator.matrix.spec import MatrixError

    bad = MATRIX.split("analyze:")[0] + textwrap.dedent("""\
        analyze:
          families: [geometry, vibes]
          windows: many
        """)
    path = tmp_path / "m.yaml"
    path.write_text(bad.format(store=tmp_path / "a"))
    with pytest.raises(MatrixError) as err:
        load_matrix(path)
    text = str(err.value)
    assert "m.yaml:13: analyze.families[1]: unknown family 'vibes'" in text
    assert "m.yaml:14: analyze.windows: expected an integer, got 'many'" in text
    assert not (tmp_path / "a").exists()


@pytest.mark.parametrize("first", ["intact.analysis.kind", "intact.kinds"])
def test_the_analyze_kind_registers_whichever_module_a_process_imports_first(first):
    """A Ray worker unpickling the kind imports its module first (a circular import once
    failed every analysis job there); a driver imports `intact.kinds` first."""
    import subprocess
    import sys

    code = (
        f"import {first}\nfrom intact.kinds import CHECKPOINT_KINDS\n"
        "print(sorted(CHECKPOINT_KINDS))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "['analyze']"


def test_a_multitask_checkpoint_gets_each_tasks_purity_among_all_its_tasks(tmp_path):
    """Task purity needs every task of a shared encoder: each task's job reads the cell's
    other datasets, pools the same conditions, and writes its own task's row."""
    from intact.provenance import code_identity
    from orchestrator.executors.serial import run_matrix
    from orchestrator.matrix.load import load_matrix
    from orchestrator.store import Store

    text = (
        MATRIX.replace("tasks: [tworoom]", "tasks: [tworoom, pusht]")
        .replace("  axes:", "  multitask: true\n  axes:")
        .replace("epochs: all\n  windows", "epochs: last\n  families: [family]\n  windows")
    )
    path = tmp_path / "m.yaml"
    path.write_text(text.format(store=tmp_path / "a"))
    rep = run_matrix(load_matrix(path), Store(tmp_path / "a"), code=code_identity())
    # goal_intact's 2 tasks at the last epoch; LeWM has no actor, so no family jobs at all
    assert not rep.failed and rep.ran["analyze"] == 2
    rows = Store(tmp_path / "a").read_rows("analyze").to_pylist()
    purity = {(r["objective"], r["task"]): r["value"] for r in rows if r["metric"] == "task_purity"}
    assert set(purity) == {("goal_intact", "tworoom"), ("goal_intact", "pusht")}
    assert all(0 <= v <= 1 for v in purity.values()), purity
    # a single-task checkpoint has no other task to be pure against
    single = Store(tmp_path / "s")
    path.write_text(text.replace("multitask: true", "multitask: false").format(store=single.root))
    run_matrix(load_matrix(path), single, code=code_identity())
    assert not [r for r in single.read_rows("analyze").to_pylist() if r["metric"] == "task_purity"]
