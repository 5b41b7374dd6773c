"""The arithmetic of the paired tests: exact binomial tails, ranks, correlations and
bootstrap percentiles, in numpy (no scipy: the project does not otherwise need it).

The McNemar tail is summed in log space, so it stays exact to double precision for the
hundreds of thousands of discordant pairs a large matrix produces, where the binomial
coefficients themselves overflow any float.
"""

from __future__ import annotations

import math

import numpy as np


def log_binomial_cdf_half(k: int, n: int) -> float:
    """log P(X <= k) for X ~ Binomial(n, 1/2).

    The log coefficients come from the ratio C(n, i+1) / C(n, i) = (n - i) / (i + 1), summed
    cumulatively, then log-sum-exp; nothing is ever exponentiated before the end."""
    if k < 0:
        return -math.inf
    if k >= n:
        return 0.0
    i = np.arange(k, dtype=np.float64)
    log_c = np.concatenate([[0.0], np.cumsum(np.log(n - i) - np.log(i + 1.0))])
    top = float(log_c.max())
    return top + math.log(float(np.exp(log_c - top).sum())) - n * math.log(2.0)


def mcnemar_exact(a_only: int, b_only: int) -> float:
    """Exact two-sided McNemar p: twice the smaller tail of Binomial(discordant, 1/2) at the
    smaller discordant count, capped at 1 (no continuity correction, no normal
    approximation: the paper's counts are far too lopsided for either)."""
    if a_only < 0 or b_only < 0:
        raise ValueError(f"discordant counts must be >= 0, got {a_only}, {b_only}")
    n = a_only + b_only
    if n == 0:
        return 1.0
    log_p = math.log(2.0) + log_binomial_cdf_half(min(a_only, b_only), n)
    p = math.exp(log_p)
    return 1.0 if p > 1.0 - 1e-12 else p  # a tail of one half exactly, up to rounding


def holm(p_values: list[float]) -> list[float]:
    """Holm's step-down adjustment of k p-values (family-wise error across the k tests, no
    independence assumed): the i-th smallest times (k - i), made monotone, capped at 1; in
    the input's order."""
    k = len(p_values)
    order = sorted(range(k), key=lambda i: p_values[i])
    out = [1.0] * k
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (k - rank) * p_values[i]))
        out[i] = running
    return out


def rank_rows(values: np.ndarray) -> np.ndarray:
    """Average ranks (1-based, ties share the mean of their positions) along the last axis,
    for many rows at once: one bootstrap resample per row."""
    a = np.atleast_2d(np.asarray(values, dtype=np.float64))
    n = a.shape[1]
    order = np.argsort(a, axis=1, kind="stable")
    s = np.take_along_axis(a, order, axis=1)
    pos = np.broadcast_to(np.arange(n), a.shape)
    starts = np.ones(a.shape, dtype=bool)
    starts[:, 1:] = s[:, 1:] != s[:, :-1]
    ends = np.ones(a.shape, dtype=bool)
    ends[:, :-1] = starts[:, 1:]
    first = np.maximum.accumulate(np.where(starts, pos, 0), axis=1)
    last = np.minimum.accumulate(np.where(ends, pos, n)[:, ::-1], axis=1)[:, ::-1]
    ranks = np.empty_like(a)
    np.put_along_axis(ranks, order, (first + last) / 2.0 + 1.0, axis=1)
    return ranks.reshape(np.shape(values)) if np.ndim(values) == 1 else ranks


def pearson_rows(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Pearson r along the last axis (NaN where either side has no spread)."""
    x = np.atleast_2d(x)
    y = np.atleast_2d(y)
    xc = x - x.mean(axis=1, keepdims=True)
    yc = y - y.mean(axis=1, keepdims=True)
    den = np.sqrt((xc * xc).sum(axis=1) * (yc * yc).sum(axis=1))
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (xc * yc).sum(axis=1) / den
    return np.where(den > 0, r, np.nan)


def percentile_ci(samples: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """The central `level` interval of bootstrap samples (NaN resamples left out)."""
    finite = samples[np.isfinite(samples)]
    if finite.size == 0:
        return (math.nan, math.nan)
    tail = (1.0 - level) / 2.0 * 100.0
    lo, hi = np.percentile(finite, [tail, 100.0 - tail])
    return (float(lo), float(hi))
