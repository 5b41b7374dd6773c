"""`analyze`: the paper's mechanism measurements of a checkpoint, as a checkpoint kind
(`intact.kinds`): one job per checkpoint x task, one row per metric.

A matrix declares it next to `eval`:

    analyze:
      epochs: all                    # E1..E5 in the factorial
      families: [geometry, probes, actor, family]
      windows: 64                    # the fixed sequences per task of the actor families

Families (definitions in `intact.analysis.metrics`):

- geometry: effective rank, per-dimension std, collapsed fraction, mean pairwise cosine,
  S_rank, S_shell, SRS on the latents of `rows` frames of the test episodes;
- probes: frozen linear probes fitted on train-episode rows and scored on test-episode rows
  (episode-disjoint): physical state from z_t (`state_r2`), the action block from
  (z_t, z_t+block) (`action_r2`);
- actor: on `windows` fixed test windows, forward MSE of the predictor, deployment NLL and
  RMSE of the goal call (z-scored actions), the shuffled-goal delta-NLL, G_sep between the
  deployed and a shuffled goal condition, and the symmetric KL between the local and goal
  calls' conditionals;
- family: predicted-expert relations of the same transitions in the task's native action
  coordinates: linear CKA, kNN overlap and pointwise R^2 of the deployed mean action
  against the expert's; on a multitask checkpoint also the intent task purity of the task's
  deployed goal conditions among those of all the cell's tasks (`windows` each, every task
  through its own head), so the kind reads the cell's other datasets (`cross_task`).

The actor and family families need an INTACT Predictor: a cell without one (LeWM) gets no
jobs for them, as the paper excludes such cells. Every choice is seeded by the
job's `seed`, so a job id means one set of numbers.

Every row also says whether its cell belongs to the paper's headline mechanism cohort
(the column `cohort_headline`, set by `intact.analysis.measure.headline_cohort`), which
`intact results correlate --estimator pooled` keeps by default: intent-only, inverse-only
and LeWM cells compute family metrics too, but the paper leaves them out of that figure.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from intact.kinds import CHECKPOINT_KINDS, CheckpointKind, KindContext, KindJob, register

FAMILIES: tuple[str, ...] = ("geometry", "probes", "actor", "family")
ACTOR_FAMILIES: tuple[str, ...] = ("actor", "family")  # need an INTACT Predictor
DEFAULTS: dict[str, Any] = {
    "families": list(FAMILIES),
    "windows": 64,  # the paper's 64 sequences per task
    "rows": 512,  # frames the geometry is measured on
    "probe_rows": 2000,  # training rows of a probe (its test rows: a quarter of that)
    "knn": 10,
    "seed": 0,
}
_INTS = ("windows", "rows", "probe_rows", "knn", "seed")


class AnalyzeKind(CheckpointKind):
    name = "analyze"
    key = "analyze"
    code = ("intact.analysis.kind",)
    cross_task = True  # task purity pools the intents of every task of a shared encoder

    def validate(self, block: dict[str, Any], ctx: KindContext, fail: Any) -> None:
        allowed = ", ".join(["epochs", "resources", *DEFAULTS])
        for key, value in block.items():
            if key not in DEFAULTS:
                fail((key,), "unknown key", allowed)
            elif key == "families":
                if not isinstance(value, list) or not value:
                    fail((key,), f"expected a list of families, got {value!r}", ", ".join(FAMILIES))
                    continue
                for i, f in enumerate(value):
                    if f not in FAMILIES:
                        fail((key, i), f"unknown family {f!r}", ", ".join(FAMILIES))
                    elif value.index(f) != i:
                        fail((key, i), f"duplicate value {f!r}")
            elif isinstance(value, bool) or not isinstance(value, int):
                fail((key,), f"expected an integer, got {value!r}", "an integer")
            elif key == "seed" and value < 0:
                fail((key,), f"must be >= 0, got {value}", ">= 0")
            elif key != "seed" and value < (2 if key != "knn" else 1):
                fail((key,), f"too small: {value}", ">= 2" if key != "knn" else ">= 1")

    def jobs(self, block: dict[str, Any], ctx: KindContext, task: str) -> list[KindJob]:
        config = {**DEFAULTS, **block}
        wanted = [f for f in FAMILIES if f in config["families"]]  # canonical order
        if ctx.has_actor is False:  # the paper excludes such cells from the actor families
            wanted = [f for f in wanted if f not in ACTOR_FAMILIES]
        if not wanted:
            return []
        config["families"] = wanted
        return [KindJob(config, {}, cost=len(wanted))]

    def run(
        self, config, *, checkpoint, dataset_dir, threads, device, peer_dirs=None
    ) -> list[dict[str, Any]]:
        # the computation (torch, the models) is imported by the job, not by the registry:
        # reading a matrix registers this kind and must not load torch
        from intact.analysis.measure import analyze

        peers = {t: Path(d) for t, d in (peer_dirs or {}).items()}
        return analyze(config, Path(checkpoint), Path(dataset_dir), device, peers, threads)

    def summarize(self, rows: list[dict[str, Any]]) -> dict[str, float]:
        return {f"{r['family']}.{r['metric']}": float(r["value"]) for r in rows}

    def core_s(self, config: dict[str, Any], ctx: KindContext) -> float | None:
        from intact import costs  # the measured figures live with the other kinds' (interface)

        return costs.analyze_cost(ctx.preset, config["families"], config["windows"]).core_s


if AnalyzeKind.name not in CHECKPOINT_KINDS:
    register(AnalyzeKind())
