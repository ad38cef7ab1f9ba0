"""Spectral numerics shared by validation, lowering, resolving and cameras: integrals of tabulated spectra over
bins, cumulative distributions, and restricting a measured spectrum to a grid.

A leaf module (numpy only): :mod:`simulator.scene` validates with it, :mod:`simulator.lower` lowers with it,
:mod:`simulator.resolve` resamples database spectra with it and :mod:`simulator.camera` integrates the
colour-matching functions with it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike


def integrate_bins(xp: ArrayLike, fp: ArrayLike, edges: ArrayLike, *, times_x: bool = False
                   ) -> tuple[np.ndarray, float]:
    """Integrate the piecewise-linear interpolant of ``(xp, fp)`` (zero outside) over each bin.

    Parameters
    ----------
    xp, fp : sequence of float
        Tabulated abscissae (strictly increasing) and values.
    edges : ndarray
        Bin edges, increasing.
    times_x : bool
        Integrate ``f(x) * x`` instead of ``f(x)`` (exactly: the integrand is quadratic on each segment); used to
        turn a spectral power distribution into photons per bin.

    Returns
    -------
    per_bin : ndarray
        Integral over each bin, ``len(edges) - 1`` values.
    total : float
        Integral over the whole tabulated range.
    """
    x = np.asarray(xp, dtype=float)
    f = np.asarray(fp, dtype=float)
    slope_all = np.diff(f) / np.diff(x)

    def segment(i: np.ndarray, dx: np.ndarray) -> np.ndarray:
        # integral over [x_i, x_i + dx] of f_i + s t (times x_i + t when times_x)
        fi, si = f[i], slope_all[i]
        if not times_x:
            return fi * dx + 0.5 * si * dx * dx
        xi = x[i]
        return fi * xi * dx + 0.5 * (fi + si * xi) * dx * dx + si * dx**3 / 3.0

    seg = np.arange(len(x) - 1)
    cum = np.concatenate(([0.0], np.cumsum(segment(seg, np.diff(x)))))

    def antiderivative(e: np.ndarray) -> np.ndarray:
        e = np.clip(e, x[0], x[-1])
        i = np.clip(np.searchsorted(x, e, side="right") - 1, 0, len(x) - 2)
        return cum[i] + segment(i, e - x[i])

    big = antiderivative(np.asarray(edges, dtype=float))
    return np.diff(big), float(cum[-1])


def cdf_of(mass: np.ndarray) -> np.ndarray:
    c = np.cumsum(mass, dtype=float)
    c /= c[-1]
    c[-1] = 1.0
    return np.ascontiguousarray(c)


def on_grid(wavelength_nm, values, points: np.ndarray, resample: Callable) -> tuple[np.ndarray, np.ndarray]:
    """A measured spectrum restricted to the grid's range, zero outside its measured range.

    The points are the grid's (bin centres, outer edges, a line source), the measured points that fall inside the
    grid, and a zero just beyond each end of the measured range when the grid extends past it; the linear
    interpolant through them equals the measured one inside the measured range (so a coarse grid keeps the
    measured shape for the emission distribution) and zero outside, and its values at the grid points are the
    linear interpolation of the measurement.
    """
    w = np.asarray(wavelength_nm, dtype=float)
    lo, hi = points[0], points[-1]
    eps = 1e-6  # nm: the step to zero at the end of the measured range
    extra = [w[(w >= lo) & (w <= hi)]]
    if w[0] - eps > lo:
        extra.append([w[0] - eps])
    if w[-1] + eps < hi:
        extra.append([w[-1] + eps])
    merged = np.unique(np.concatenate([points, *[np.asarray(x, dtype=float) for x in extra]]))
    vals, _ = resample(w, values, merged)
    return merged, vals
