"""Standard errors of Monte Carlo estimates: binomial fractions, means of per-photon values, ratios of sums.

A leaf module (numpy only), used by the estimators' tally-to-result conversions and by the cameras.

References
----------
The delta method for a ratio of sums: e.g. Cochran, *Sampling Techniques*, 3rd ed. (Wiley, 1977), section 6.4.
"""

from __future__ import annotations

import numpy as np


def add_rows_in_order(total: np.ndarray, rows: np.ndarray) -> None:
    """``total += rows.sum(axis=0)`` in place, adding the rows strictly in order, so that the rounding does not
    depend on how the rows were batched (a sum over a batch would pair them differently).

    The same sums as ``np.add.accumulate(np.concatenate((total[None], rows)), axis=0)[-1]`` bit for bit, without
    its (rows + 1) x cells temporary: for camera images that copy was most of light tracing's per-chunk cost
    (0.43 CPU s of a 240 x 512 x 21 image's moments per chunk, against 0.11 in place; docs/camera.md).
    """
    for r in rows:
        total += r


def binomial_stderr(counts: np.ndarray, n: int) -> np.ndarray:
    """Standard error of the fraction ``counts / n`` of independent Bernoulli trials."""
    p = np.asarray(counts, dtype=float) / n
    return np.sqrt(np.maximum(p * (1.0 - p), 0.0) / max(n - 1, 1))


def mean_stderr(total: np.ndarray, total_sq: np.ndarray, n: int) -> np.ndarray:
    """Standard error of the mean of ``n`` per-photon values given their sum and sum of squares."""
    mean = np.asarray(total, dtype=float) / n
    var = np.maximum(np.asarray(total_sq, dtype=float) / n - mean * mean, 0.0) * n / max(n - 1, 1)
    return np.sqrt(var / n)


def energy_fractions(energy: np.ndarray, energy_sq: np.ndarray, energy_xy: np.ndarray, launched: np.ndarray,
                     n: int) -> tuple[np.ndarray, np.ndarray]:
    """Energy fractions ``R = sum(x) / sum(e0)`` of ``n`` photons and their standard errors, from the per-photon
    sums of ``x``, ``x^2`` and ``x e0`` and ``launched = (sum(e0), sum(e0^2))``: the delta method for a ratio of
    sums, Var(R) = sum((x - R e0)^2) / (sum e0)^2, with the n / (n - 1) correction."""
    sy, syy = launched
    ratio = energy / sy
    resid = np.maximum(energy_sq - 2.0 * ratio * energy_xy + ratio * ratio * syy, 0.0)
    return ratio, np.sqrt(resid * n / max(n - 1, 1)) / sy
