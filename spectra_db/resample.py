"""Resampling of measured spectra onto a simulation's wavelengths."""

from __future__ import annotations

import numpy as np


def resample(wavelength_nm, values, grid_nm) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation of a measured spectrum at ``grid_nm``; zero outside the measured range.

    Parameters
    ----------
    wavelength_nm, values : array_like
        The measured spectrum (strictly increasing wavelengths).
    grid_nm : array_like
        Wavelengths to evaluate at (nm).

    Returns
    -------
    values : ndarray
        Interpolated values, 0 where ``grid_nm`` lies outside ``[wavelength_nm[0], wavelength_nm[-1]]``.
    outside : ndarray of bool
        Where ``grid_nm`` lies outside the measured range.
    """
    w = np.asarray(wavelength_nm, dtype=float)
    v = np.asarray(values, dtype=float)
    g = np.asarray(grid_nm, dtype=float)
    out = np.interp(g, w, v, left=0.0, right=0.0)
    outside = (g < w[0]) | (g > w[-1])
    return out, outside
