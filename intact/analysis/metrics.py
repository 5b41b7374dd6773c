"""The paper's mechanism measurements as plain functions of arrays, each defined once.

Where the paper gives a formula (appendix "Exploratory Diagnostic Definitions and
Correlations", section "Multi-Task Protocol"), the docstring cites it; where it gives none,
the docstring states our reading. Everything is float64 numpy and deterministic: an analysis
job's rows depend on the checkpoint, the data and these definitions only.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

EPS = 1e-12
# A latent dimension counts as collapsed when its standard deviation is below this share of
# the mean per-dimension standard deviation (our reading: the paper reports the fraction
# without a threshold; 1% separates a dead dimension from a merely small one).
COLLAPSED_SHARE = 0.01


def _centred(z: np.ndarray) -> np.ndarray:
    z = np.asarray(z, dtype=np.float64)
    if z.ndim != 2 or len(z) < 2:
        raise ValueError(f"expected an (n >= 2, D) array of samples, got shape {z.shape}")
    return z - z.mean(axis=0, keepdims=True)


def effective_rank(z: np.ndarray) -> float:
    """Entropy effective rank of centred samples (paper eq. for d_eff): exp of the entropy of
    the covariance eigenvalues normalised to sum 1. D for an isotropic cloud, 1 for a line."""
    zc = _centred(z)
    lam = np.clip(np.linalg.eigvalsh(zc.T @ zc / (len(zc) - 1)), 0.0, None)
    if lam.sum() <= 0:
        return 0.0
    p = lam / lam.sum()
    return float(math.exp(-(p * np.log(p + EPS)).sum()))


def chi_cv(dof: float) -> float:
    """Coefficient of variation of a chi distribution with `dof` degrees of freedom (real
    dof allowed): mean sqrt(2) G((k+1)/2) / G(k/2), variance k - mean^2."""
    if dof <= 0:
        raise ValueError(f"degrees of freedom must be > 0, got {dof}")
    mean = math.sqrt(2.0) * math.exp(math.lgamma((dof + 1) / 2) - math.lgamma(dof / 2))
    return math.sqrt(max(dof - mean * mean, 0.0)) / mean


def geometry(z: np.ndarray) -> dict[str, float]:
    """Latent geometry of samples z (n, D) (paper table `multitask_diagnostics` and eq.
    `srs_definition`):

    - effective_rank: d_eff; per_dim_std: mean per-dimension standard deviation (sigma bar);
    - collapsed_fraction: share of dimensions with std below `COLLAPSED_SHARE` x sigma bar;
    - mean_cosine: mean cosine over distinct pairs of (uncentred) samples;
    - s_rank = d_eff / D; s_shell = exp(-|log(CV_r / CV_chi(d_eff))|) with r the radii of
      the centred samples; srs = 100 sqrt(s_rank s_shell)."""
    zf = np.asarray(z, dtype=np.float64)
    zc = _centred(zf)
    n, d = zc.shape
    std = zc.std(axis=0, ddof=1)
    rank = effective_rank(zf)
    unit = zf / np.maximum(np.linalg.norm(zf, axis=1, keepdims=True), EPS)
    gram = unit @ unit.T
    cosine = (gram.sum() - np.trace(gram)) / (n * (n - 1))
    radii = np.linalg.norm(zc, axis=1)
    cv_r = radii.std(ddof=1) / max(radii.mean(), EPS)
    s_rank = rank / d
    s_shell = math.exp(-abs(math.log(max(cv_r, EPS) / chi_cv(rank)))) if rank > 0 else 0.0
    return {
        "effective_rank": rank,
        "per_dim_std": float(std.mean()),
        "collapsed_fraction": float((std < COLLAPSED_SHARE * std.mean()).mean()),
        "mean_cosine": float(cosine),
        "s_rank": float(s_rank),
        "s_shell": float(s_shell),
        "srs": float(100.0 * math.sqrt(s_rank * s_shell)),
    }


def r2_score(pred: np.ndarray, target: np.ndarray) -> float:
    """Coefficient of determination averaged uniformly over output dimensions (the pointwise
    action R^2 and the probes' score); a constant target dimension is left out."""
    p = np.asarray(pred, dtype=np.float64).reshape(len(pred), -1)
    t = np.asarray(target, dtype=np.float64).reshape(len(target), -1)
    ss_tot = ((t - t.mean(axis=0)) ** 2).sum(axis=0)
    keep = ss_tot > EPS
    if not keep.any():
        raise ValueError("every target dimension is constant: R^2 is undefined")
    ss_res = ((t - p) ** 2).sum(axis=0)
    return float((1.0 - ss_res[keep] / ss_tot[keep]).mean())


def ridge_probe(
    x_train: np.ndarray,
    y_train: np.ndarray,
    x_test: np.ndarray,
    y_test: np.ndarray,
    alpha: float = 1e-3,
) -> float:
    """A frozen linear probe's held-out R^2 (the paper's episode-disjoint probes; the split
    is the caller's): inputs standardised by the training rows, ridge with intercept and
    penalty `alpha` x n, scored on the test rows."""
    xtr = np.asarray(x_train, dtype=np.float64)
    mu, sd = xtr.mean(axis=0), xtr.std(axis=0) + 1e-8
    a = np.hstack([(xtr - mu) / sd, np.ones((len(xtr), 1))])
    b = np.asarray(y_train, dtype=np.float64).reshape(len(xtr), -1)
    reg = alpha * len(xtr) * np.eye(a.shape[1])
    reg[-1, -1] = 0.0  # the intercept is not penalised
    w = np.linalg.solve(a.T @ a + reg, a.T @ b)
    xte = (np.asarray(x_test, dtype=np.float64) - mu) / sd
    pred = np.hstack([xte, np.ones((len(xte), 1))]) @ w
    return r2_score(pred, y_test)


def linear_cka(x: np.ndarray, y: np.ndarray) -> float:
    """Linear CKA between two representations of the same samples (Kornblith et al. 2019):
    ||Yc^T Xc||_F^2 / (||Xc^T Xc||_F ||Yc^T Yc||_F); 1 for representations equal up to a
    rotation and scale, invariant to the dimension of each."""
    xc, yc = _centred(x), _centred(y)
    num = np.linalg.norm(yc.T @ xc) ** 2
    den = np.linalg.norm(xc.T @ xc) * np.linalg.norm(yc.T @ yc)
    return float(num / den) if den > 0 else 0.0


def knn_overlap(x: np.ndarray, y: np.ndarray, k: int = 10) -> float:
    """Local kNN overlap (our reading of the paper's "local kNN overlap"): for each sample,
    the share of its k nearest neighbours (Euclidean, itself excluded) under x that are also
    among its k nearest under y, averaged over samples. Ties break by index."""
    nx, ny = _neighbours(x, k), _neighbours(y, k)
    shared = [len(set(a).intersection(b)) for a, b in zip(nx, ny, strict=True)]
    return float(np.mean(shared) / k)


def _neighbours(a: np.ndarray, k: int) -> np.ndarray:
    """Indices of each sample's k nearest others (Euclidean, itself excluded, ties by index)."""
    a = np.asarray(a, dtype=np.float64).reshape(len(a), -1)
    n = len(a)
    if not 1 <= k < n:
        raise ValueError(f"k must be in [1, {n - 1}] for {n} samples, got {k}")
    sq = (a * a).sum(1)
    d = sq[:, None] + sq[None, :] - 2.0 * (a @ a.T)  # n x n, not n x n x dim in memory
    np.fill_diagonal(d, np.inf)
    return np.argsort(d, axis=1, kind="stable")[:, :k]


def task_purity(x: np.ndarray, labels: np.ndarray, of: Any, k: int = 10) -> float:
    """Intent task purity (our reading; the paper names it beside kNN overlap in its
    alignment figure and finds it negatively associated with SR, without a formula): over
    the pooled intents of all of a shared encoder's tasks, the share of the k nearest
    neighbours (Euclidean, itself excluded) of each sample of task `of` that belong to `of`.
    With equal counts per task, 1 means the tasks occupy separate regions and 1 / tasks that
    they are mixed as by chance."""
    labels = np.asarray(labels)
    if len(labels) != len(x):
        raise ValueError(f"{len(labels)} labels for {len(x)} samples")
    mine = np.flatnonzero(labels == of)
    if not len(mine):
        raise ValueError(f"no sample of {of!r}")
    near = _neighbours(x, k)[mine]
    return float((labels[near] == of).mean())


def gaussian_nll(mean: np.ndarray, std: np.ndarray, target: np.ndarray) -> float:
    """Mean over samples and dimensions of the diagonal-Gaussian NLL: the training loss's
    reduction (`intact.models.actor.gaussian_nll`), so the numbers compare with it."""
    m, s, t = (np.asarray(a, dtype=np.float64) for a in (mean, std, target))
    return float((0.5 * ((t - m) / s) ** 2 + np.log(s) + 0.5 * math.log(2 * math.pi)).mean())


def g_sep(
    mu: np.ndarray, sigma: np.ndarray, mu_other: np.ndarray, sigma_other: np.ndarray
) -> float:
    """Condition response (paper eq. `gsep_definition`): the per-sample RMS over action
    dimensions of the mean shift between two goal conditions, standardised by the mean of
    their variances, averaged over samples."""
    mu, sigma, mu_o, sigma_o = (np.asarray(a, dtype=np.float64) for a in
                                (mu, sigma, mu_other, sigma_other))  # fmt: skip
    ratio = (mu - mu_o) ** 2 / (0.5 * (sigma**2 + sigma_o**2) + EPS)
    return float(np.sqrt(ratio.reshape(len(ratio), -1).mean(axis=1)).mean())


def symmetric_kl(
    mu_a: np.ndarray, sigma_a: np.ndarray, mu_b: np.ndarray, sigma_b: np.ndarray
) -> float:
    """KL(a||b) + KL(b||a) of two diagonal Gaussians, summed over dimensions and averaged
    over samples (our reading of the paper's "symmetric KL between action conditionals")."""
    ma, sa, mb, sb = (np.asarray(a, dtype=np.float64) for a in (mu_a, sigma_a, mu_b, sigma_b))
    va, vb = sa**2, sb**2
    kl_ab = 0.5 * (va / vb + (mb - ma) ** 2 / vb - 1.0 + np.log(vb / va))
    kl_ba = 0.5 * (vb / va + (ma - mb) ** 2 / va - 1.0 + np.log(va / vb))
    return float((kl_ab + kl_ba).reshape(len(ma), -1).sum(axis=1).mean())
