"""`weights`: the norms of a checkpoint's parameters, one row per norm."""

from __future__ import annotations

from typing import Any

from intact.kinds import CheckpointKind, KindContext, KindJob, register

NORMS = ("l2", "max_abs")


class WeightNorms(CheckpointKind):
    name = "weights"  # the job kind: id prefix, store folder rows/weights/, status row
    key = "weights"  # the matrix key that declares its jobs
    code = ("intact.train",)  # the science its rows rest on: the checkpoint loader

    def validate(self, block: dict[str, Any], ctx: KindContext, fail: Any) -> None:
        for key in block:
            if key != "norms":
                fail((key,), "unknown key", "epochs, resources, norms")
        norms = block.get("norms", list(NORMS))
        if not isinstance(norms, list) or not norms:
            fail(("norms",), f"expected a list of norms, got {norms!r}", ", ".join(NORMS))
            return
        for i, norm in enumerate(norms):
            if norm not in NORMS:
                fail(("norms", i), f"unknown norm {norm!r}", ", ".join(NORMS))

    def jobs(self, block: dict[str, Any], ctx: KindContext, task: str) -> list[KindJob]:
        norms = [n for n in NORMS if n in block.get("norms", NORMS)]  # canonical order
        return [KindJob({"norms": norms})]

    def run(self, config, *, checkpoint, dataset_dir, threads, device) -> list[dict[str, Any]]:
        import torch

        from intact.train import load_checkpoint

        torch.set_num_threads(max(1, int(threads)))
        model, _ = load_checkpoint(checkpoint, device="cpu")
        flat = torch.cat([p.detach().double().flatten() for p in model.parameters()])
        values = {"l2": flat.norm().item(), "max_abs": flat.abs().max().item()}
        return [{"family": "weights", "metric": n, "value": values[n]} for n in config["norms"]]

    def summarize(self, rows: list[dict[str, Any]]) -> dict[str, float]:
        return {f"weights.{r['metric']}": float(r["value"]) for r in rows}


register(WeightNorms())
