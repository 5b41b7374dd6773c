"""The language above plain YAML: `range` for seeds and numeric sweeps, `include` of another
matrix file; errors keep naming the file, line and key (the included file's own)."""

from __future__ import annotations

from pathlib import Path

import pytest

from orchestrator.matrix.graph import expand
from orchestrator.matrix.load import load_matrix
from orchestrator.matrix.spec import MatrixError

BODY = """\
name: lang
train:
  preset: smoke
  axes: {{seed: {seeds}, objective: [lewm]}}
eval:
  eval_seed: [0]
  episodes: 2
  planners: {{direct: {{}}}}
"""


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("seeds", "expected"),
    [
        ("{range: [0, 5]}", [0, 1, 2, 3, 4]),
        ("{range: [10, 0, -5]}", [10, 5]),
        ("{range: [0, 200]}", list(range(200))),
    ],
)
def test_range_expands_to_the_list_it_stands_for(tmp_path, seeds, expected):
    m = load_matrix(write(tmp_path, "m.yaml", BODY.format(seeds=seeds)))
    assert m.spec.train.axes.seed == expected
    listed = load_matrix(write(tmp_path, "l.yaml", BODY.format(seeds=str(expected))))
    a, b = expand(m.resolved, "c0"), expand(listed.resolved, "c0")
    assert [t.id for t in a.trains] == [t.id for t in b.trains]


def test_a_float_range_reads_back_as_written(tmp_path):
    text = BODY.format(seeds="[0]").replace(
        "  axes:", "  variants: {v: {base: lewm, sigreg_weight: 0.5}}\n  axes:"
    )
    from orchestrator.matrix.spec import _range_items

    assert _range_items([0.01, 0.05, 0.01], "f", 1, "k") == [0.01, 0.02, 0.03, 0.04]
    assert load_matrix(write(tmp_path, "m.yaml", text)).spec.train.variants["v"]


@pytest.mark.parametrize(
    ("seeds", "fragment"),
    [
        ("{range: [0]}", "a range is [start, stop]"),
        ("{range: [0, 5, 0]}", "step may not be 0"),
        ("{range: [5, 0]}", "is empty"),
        ("{range: [0, 10000000]}", "has 10,000,000 values"),
        ("{range: [a, b]}", "a range is [start, stop]"),
    ],
)
def test_a_bad_range_names_its_line(tmp_path, seeds, fragment):
    path = write(tmp_path, "m.yaml", BODY.format(seeds=seeds))
    with pytest.raises(MatrixError) as err:
        load_matrix(path)
    assert str(err.value).startswith(f"{path}:4: train.axes.seed: ") and fragment in str(err.value)


def test_include_merges_the_base_under_the_matrix(tmp_path):
    base = write(tmp_path, "base.yaml", BODY.format(seeds="[0, 1]"))
    over = write(
        tmp_path,
        "over.yaml",
        f"include: {base.name}\nname: over\ntrain:\n  axes: {{seed: [7], objective: [lewm]}}\n",
    )
    m = load_matrix(over)
    assert m.spec.name == "over" and m.spec.train.axes.seed == [7]
    assert m.spec.train.preset == "smoke" and list(m.spec.eval.planners) == ["direct"]


def test_an_error_in_an_included_file_names_that_file(tmp_path):
    base = write(tmp_path, "base.yaml", BODY.format(seeds="[0]").replace("[lewm]", "[nope]"))
    over = write(tmp_path, "over.yaml", f"include: [{base.name}]\nname: over\n")
    with pytest.raises(MatrixError) as err:
        load_matrix(over)
    assert str(err.value).startswith(f"{base}:4: train.axes.objective[0]: unknown name 'nope'")
    fixed = write(
        tmp_path, "fix.yaml", f"include: {base.name}\ntrain:\n  axes: {{objective: [lewm]}}\n"
    )
    m = load_matrix(fixed)  # mappings merge key by key: the base's seeds stay
    assert m.spec.train.axes.seed == [0] and m.spec.train.axes.objective == ["lewm"]


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("include: missing.yaml\n", "no such file"),
        ("include: self.yaml\n", "includes itself"),
        ("include: {a: 1}\n", "expected a file or a list of files"),
    ],
)
def test_bad_includes(tmp_path, text, fragment):
    path = write(tmp_path, "self.yaml", text)
    with pytest.raises(MatrixError) as err:
        load_matrix(path)
    assert str(err.value).startswith(f"{path}:1: include: ") and fragment in str(err.value)


def test_an_include_cycle_is_refused(tmp_path):
    write(tmp_path, "a.yaml", "include: b.yaml\nname: a\n")
    write(tmp_path, "b.yaml", "include: a.yaml\nname: b\n")
    with pytest.raises(MatrixError, match="includes itself"):
        load_matrix(tmp_path / "a.yaml")


def test_zip_pairs_axes_instead_of_crossing_them(tmp_path):
    text = BODY.format(seeds="[0, 1]").replace(
        "objective: [lewm]}", "objective: [lewm, goal_intact], zip: [[seed, objective]]}"
    )
    text = text.replace("eval_seed: [0]", "eval_seed: [0, 1]").replace(
        "planners: {direct: {}}",
        "planners: {direct: {}, random: {}}\n  zip: [[planner, eval_seed]]",
    )
    m = load_matrix(write(tmp_path, "z.yaml", text))
    g = expand(m.resolved, "c0")
    assert sorted((t.axes["objective"], t.axes["seed"]) for t in g.trains) == [
        ("goal_intact", 1), ("lewm", 0),
    ]  # fmt: skip
    pairs = {(s.axes["planner"], s.axes["eval_seed"]) for s in g.evals}
    assert pairs == {("direct", 0), ("random", 1)}
    assert len(g.evals) == 2 * 2  # two cells x two zipped (planner, eval seed) pairs


@pytest.mark.parametrize(
    ("zip_", "fragment"),
    [
        ("[[seed]]", "a zip names two axes or more"),
        ("[[seed, objective], [objective, seed]]", "is in two zip groups"),
        ("[[seed, objective, seed]]", "zipped axes need as many values each"),
    ],
)
def test_bad_zips(tmp_path, zip_, fragment):
    text = BODY.format(seeds="[0, 1, 2]").replace(
        "objective: [lewm]}", f"objective: [lewm], zip: {zip_}}}"
    )
    with pytest.raises(MatrixError, match=fragment):
        load_matrix(write(tmp_path, "z.yaml", text))


def test_blocks_are_sub_matrices_sharing_the_file_and_their_jobs_are_a_union(tmp_path):
    from orchestrator.matrix.graph import expand_matrix

    text = BODY.format(seeds="[0]") + (
        "blocks:\n"
        "  - train: {axes: {seed: [0, 1], objective: [lewm]}}\n"
        "    eval: {planners: {random: {}}}\n"
        "  - train: {axes: {seed: [0], objective: [goal_intact]}}\n"
        "  - {}\n"
    )
    m = load_matrix(write(tmp_path, "b.yaml", text))
    assert len(m.blocks) == 3
    g = expand_matrix(m, "c0")
    cells = sorted((t.axes["objective"], t.axes["seed"]) for t in g.trains)
    assert cells == [("goal_intact", 0), ("lewm", 0), ("lewm", 1)]  # lewm seed 0 once
    planners = {(s.axes["objective"], s.axes["seed"], s.axes["planner"]) for s in g.evals}
    # mappings merge key by key: block 0 adds random to the shared direct
    assert planners == {("lewm", 0, "random"), ("lewm", 1, "random"), ("lewm", 1, "direct"),
                        ("goal_intact", 0, "direct"), ("lewm", 0, "direct")}  # fmt: skip
    assert len(g.evals) == len(planners)
    single = load_matrix(write(tmp_path, "s.yaml", BODY.format(seeds="[0]")))
    lone = {t.id for t in expand_matrix(single, "c0").trains}
    assert lone <= {t.id for t in g.trains}  # the same cell has the same id in a block


@pytest.mark.parametrize(
    ("blocks", "fragment"),
    [
        ("blocks: []\n", "expected a non-empty list"),
        ("blocks: [{name: other}]\n", "blocks[0].name: is shared by every block"),
        (
            "blocks:\n  - train: {axes: {seed: [0], objective: [nope]}}\n",
            ":10: train.axes.objective[0]: unknown name 'nope'",
        ),  # fmt: skip
    ],
)
def test_bad_blocks(tmp_path, blocks, fragment):
    path = write(tmp_path, "b.yaml", BODY.format(seeds="[0]") + blocks)
    with pytest.raises(MatrixError) as err:
        load_matrix(path)
    assert fragment in str(err.value)
