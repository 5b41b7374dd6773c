"""Training windows over an episode-concatenated dataset.

A window is W frames taken every B (= action block) rows, with the W-1 action blocks
between them and the block before the first frame (raw zeros at an episode start, as in
training and evaluation of the paper). Windows never cross an episode boundary.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class WindowIndex:
    starts: np.ndarray  # (N,) first row of each window
    has_prev: np.ndarray  # (N,) bool: a full previous block exists inside the episode


def build_windows(
    ep_len: np.ndarray,
    ep_offset: np.ndarray,
    episodes: np.ndarray,
    frames: int,
    block: int,
    stride: int = 1,
) -> WindowIndex:
    """Every start row (every `stride` rows) of the given episodes that fits a full window."""
    span = block * (frames - 1)
    starts, prev = [], []
    for ep in np.asarray(episodes, dtype=np.int64):
        off, n = int(ep_offset[ep]), int(ep_len[ep])
        last = n - 1 - span
        if last < 0:
            continue
        local = np.arange(0, last + 1, stride, dtype=np.int64)
        starts.append(off + local)
        prev.append(local >= block)
    if not starts:
        raise ValueError(f"no episode is long enough for a window of {frames} frames x {block}")
    return WindowIndex(np.concatenate(starts), np.concatenate(prev))


def action_stats(actions: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and sample std (ddof=1) over the finite actions of the given rows."""
    a = actions[rows]
    a = a[np.isfinite(a).all(axis=1)]
    if len(a) < 2:
        raise ValueError("fewer than two finite actions to compute action statistics")
    std = a.std(axis=0, ddof=1)
    return a.mean(axis=0).astype(np.float32), np.maximum(std, 1e-6).astype(np.float32)


def gather_window(
    pixels: np.ndarray,
    actions: np.ndarray,
    index: WindowIndex,
    which: np.ndarray,
    frames: int,
    block: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """-> frames (n, W, H, W, 3) uint8, raw action blocks (n, W-1, block, a),
    raw previous block (n, block, a) (zeros where none exists)."""
    s = index.starts[which]
    frame_rows = s[:, None] + block * np.arange(frames)[None, :]
    act_rows = s[:, None] + np.arange(block * (frames - 1))[None, :]
    acts = actions[act_rows].reshape(len(s), frames - 1, block, actions.shape[1])
    prev_rows = np.maximum(s[:, None] - block + np.arange(block)[None, :], 0)
    prev = np.where(index.has_prev[which][:, None, None], actions[prev_rows], 0.0)
    return pixels[frame_rows], acts.astype(np.float32), prev.astype(np.float32)
