"""The computation of the `analyze` kind (`intact.analysis.kind`): a checkpoint's latents,
probes, actor calls and family relations on one task's episodes, as metric rows."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from intact.analysis import metrics
from intact.contract import MANIFEST_FILE
from intact.data.hdf5 import EpisodeDataset
from intact.data.manifest import load_manifest
from intact.data.windows import build_windows, gather_window
from intact.objectives import goal_intent, intent_inputs, local_intent
from intact.train import load_checkpoint

# The row column of the cohort mark (`results.correlate.HEADLINE_COHORT` reads it).
HEADLINE_COHORT = "cohort_headline"


def headline_cohort(objective: dict[str, Any]) -> bool:
    """Whether a cell (its objective's fields) belongs to the paper's headline mechanism
    cohort. The paper: "Intent-only, inverse-only, and LeWM cells are excluded because a
    transition must evaluate both local and goal likelihoods through the same actor". So
    both calls must be on (local and goal weights > 0), on every transition (no Bernoulli
    endpoints, which make one call per transition) and through one shared network."""
    both = (
        float(objective.get("local_weight", 0)) > 0 and float(objective.get("goal_weight", 0)) > 0
    )
    every_transition = objective.get("endpoint_p") is None
    same_actor = objective.get("actor_sharing", "shared") == "shared"
    return both and every_transition and same_actor


def _encode(model: Any, pixels: np.ndarray, device: str, batch: int = 256) -> np.ndarray:
    out = []
    with torch.no_grad():
        for i in range(0, len(pixels), batch):
            chunk = torch.from_numpy(np.ascontiguousarray(pixels[i : i + batch])).to(device)
            out.append(model.encode(chunk).double().cpu().numpy())
    return np.concatenate(out)


def _rows_of(ds: EpisodeDataset, episodes: np.ndarray, last: bool) -> np.ndarray:
    """Every row of the given episodes (without each episode's last row unless `last`)."""
    parts = [
        np.arange(ds.ep_offset[e], ds.ep_offset[e] + ds.ep_len[e] - (0 if last else 1))
        for e in episodes
    ]
    return np.concatenate(parts) if parts else np.zeros(0, np.int64)


def analyze(
    config: dict[str, Any],
    checkpoint: Path,
    dataset_dir: Path,
    device: str,
    peer_dirs: dict[str, Path] | None = None,
    threads: int = 1,
) -> list[dict[str, Any]]:
    torch.set_num_threads(max(1, int(threads)))
    manifest = load_manifest(dataset_dir / MANIFEST_FILE)
    ds = EpisodeDataset(manifest.dataset_path)
    model, meta = load_checkpoint(checkpoint, device=device, task=manifest.task)
    rng = np.random.default_rng(int(config["seed"]))
    train_eps = np.asarray(manifest.split["train"], np.int64)
    test_eps = np.asarray(manifest.split["test"], np.int64) if manifest.split["test"] else train_eps
    pixels, actions = ds["pixels"], ds["action"]
    out: list[dict[str, Any]] = []
    cohort = headline_cohort(meta["objective"])

    def put(family: str, metric: str, value: float) -> None:
        out.append({"task": manifest.task, "epoch": int(meta["epoch"]), "family": family,
                    "metric": metric, "value": float(value), HEADLINE_COHORT: cohort})  # fmt: skip

    families = config["families"]
    if "geometry" in families:
        rows = _rows_of(ds, test_eps, last=True)
        pick = np.sort(rng.choice(rows, size=min(len(rows), config["rows"]), replace=False))
        for k, v in metrics.geometry(_encode(model, pixels[pick], device)).items():
            put("geometry", k, v)
    if "probes" in families:
        block = model.cfg.action_block
        state = ds["state"]
        tr = _probe_rows(ds, train_eps, block, config["probe_rows"], rng)
        te = _probe_rows(ds, test_eps, block, max(2, config["probe_rows"] // 4), rng)
        z_tr, z_tr_next = (
            _encode(model, pixels[tr], device),
            _encode(model, pixels[tr + block], device),
        )
        z_te, z_te_next = (
            _encode(model, pixels[te], device),
            _encode(model, pixels[te + block], device),
        )
        put("probes", "state_r2", metrics.ridge_probe(z_tr, state[tr], z_te, state[te]))
        a_tr = np.stack([actions[tr + j] for j in range(block)], axis=1)
        a_te = np.stack([actions[te + j] for j in range(block)], axis=1)
        put("probes", "action_r2", metrics.ridge_probe(
            np.hstack([z_tr, z_tr_next]), a_tr, np.hstack([z_te, z_te_next]), a_te))  # fmt: skip
    if model.actor is not None and {"actor", "family"} & set(families):
        _actor_rows(config, model, meta, ds, test_eps, rng, device, put)
    if model.actor is not None and "family" in families and len(peer_dirs or {}) > 1:
        put("family", "task_purity", _task_purity(config, checkpoint, peer_dirs, manifest.task,
                                                  device))  # fmt: skip
    return out


def _task_purity(
    config: dict[str, Any], checkpoint: Path, peer_dirs: dict[str, Path], task: str, device: str
) -> float:
    """Task purity of `task`'s deployed goal conditions among the pooled conditions of every
    task of the cell: `windows` test windows per task, drawn by a generator seeded by
    (seed, the task's place in name order), so each task's job pools the same conditions."""
    tasks = sorted(peer_dirs)
    pooled, labels = [], []
    for i, t in enumerate(tasks):
        manifest = load_manifest(peer_dirs[t] / MANIFEST_FILE)
        ds = EpisodeDataset(manifest.dataset_path)
        model, meta = load_checkpoint(checkpoint, device=device, task=t)
        episodes = np.asarray(manifest.split["test"] or manifest.split["train"], np.int64)
        rng = np.random.default_rng([int(config["seed"]), i])
        z_k, z_goal, _ = _windows(config, model, meta, ds, episodes, rng, device)
        with torch.no_grad():
            m = goal_intent(z_k, z_goal, meta["objective"]["goal_intent"]).flatten(0, 1)
        pooled.append(m.double().cpu().numpy())
        labels += [t] * len(pooled[-1])
    return metrics.task_purity(np.concatenate(pooled), np.asarray(labels), task, config["knn"])


def _probe_rows(
    ds: EpisodeDataset, episodes: np.ndarray, block: int, size: int, rng: Any
) -> np.ndarray:
    """Rows t of the episodes whose frame t + block and action block t..t+block-1 exist."""
    parts = [np.arange(ds.ep_offset[e], ds.ep_offset[e] + ds.ep_len[e] - block) for e in episodes
             if ds.ep_len[e] > block]  # fmt: skip
    rows = np.concatenate(parts) if parts else np.zeros(0, np.int64)
    if len(rows) < 2:
        raise ValueError("too few rows for a probe: the episodes are shorter than an action block")
    return np.sort(rng.choice(rows, size=min(len(rows), size), replace=False))


def _windows(config, model, meta, ds, episodes, rng, device, latents: bool = False):
    """`windows` fixed windows of the episodes in training's own shape (`frames` latents,
    H = frames - 1 steps): their latents and z-scored action blocks (`latents`), or the
    teacher steps z_k, the goal latent and the z-scored targets."""
    frames = int(meta["train"]["frames"])
    block = model.cfg.action_block
    index = build_windows(ds.ep_len, ds.ep_offset, episodes, frames, block)
    n = len(index.starts)
    which = np.sort(rng.choice(n, size=min(n, config["windows"]), replace=False))
    px, acts, prev = gather_window(ds["pixels"], ds["action"], index, which, frames, block)
    with torch.no_grad():
        z = torch.from_numpy(_encode(model, px.reshape(-1, *px.shape[2:]), device)).float()
        z = z.reshape(len(which), frames, -1).to(device)
        a = model.normalize_block(torch.from_numpy(acts).to(device))
        a_prev = model.normalize_block(torch.from_numpy(prev).to(device))
        if latents:
            return z, a, a_prev
        z_k, _, _, target = intent_inputs(z, a, a_prev)
        return z_k, z[:, -1], target


def _actor_rows(config, model, meta, ds, episodes, rng, device, put) -> None:
    """The actor and family families on `windows` fixed test windows (`_windows`)."""
    z, a, a_prev = _windows(config, model, meta, ds, episodes, rng, device, latents=True)
    with torch.no_grad():
        z_k, z_next, prev_k, target = intent_inputs(z, a, a_prev)
        kind = meta["objective"]["goal_intent"]
        m_goal = goal_intent(z_k, z[:, -1], kind)
        m_shuf = goal_intent(z_k, z[:, -1].roll(1, dims=0), kind)  # a fixed derangement
        m_local = local_intent(z_k, z_next)
        flat = lambda t: t.flatten(0, 1)  # noqa: E731
        mu, log_sd = model.act(flat(z_k), flat(m_goal), flat(prev_k), "goal")
        mu_s, log_sd_s = model.act(flat(z_k), flat(m_shuf), flat(prev_k), "goal")
        mu_l, log_sd_l = model.act(flat(z_k), flat(m_local), flat(prev_k), "local")
        pred = model.predict(z_k[:, : model.cfg.history], target[:, : model.cfg.history])
        fwd = float((pred - z_next[:, : model.cfg.history]).pow(2).mean())
    np_ = lambda t: t.double().cpu().numpy()  # noqa: E731
    tgt = np_(flat(target))
    sd, sd_s, sd_l = np_(log_sd.exp()), np_(log_sd_s.exp()), np_(log_sd_l.exp())
    nll = metrics.gaussian_nll(np_(mu), sd, tgt)
    if "actor" in config["families"]:
        put("actor", "forward_mse", fwd)
        put("actor", "deployment_nll", nll)
        put("actor", "deployment_rmse", float(np.sqrt(((np_(mu) - tgt) ** 2).mean())))
        put("actor", "shuffled_goal_delta_nll", metrics.gaussian_nll(np_(mu_s), sd_s, tgt) - nll)
        put("actor", "g_sep", metrics.g_sep(np_(mu), sd, np_(mu_s), sd_s))
        put("actor", "symmetric_kl", metrics.symmetric_kl(np_(mu_l), sd_l, np_(mu), sd))
    if "family" in config["families"]:
        native = lambda t: np_(model.denormalize_block(t).flatten(1))  # noqa: E731
        predicted, expert = native(mu), native(flat(target))
        put("family", "cka", metrics.linear_cka(predicted, expert))
        put("family", "knn_overlap", metrics.knn_overlap(predicted, expert, config["knn"]))
        put("family", "action_r2", metrics.r2_score(predicted, expert))
