"""Regression (bench/agreement.py, scene 0 of seed 20): the path estimator's light side at low dye absorption.

Excitation scattered once on the beam and again near it (within the tube, or after a wall reflection) is followed
from the light side by a walk at lambda_x. When that walk's emission was an analog absorption, a dilute dye made
it a rare event: in a scattering cuvette (mu_s 6 cm^-1) with 5e-7 M dye and a narrow-cone detector, one
light-side path in ~1e4 carried a weight of ~0.6 and about 40% of the detector's light (6 of 8 runs of 20 000
paths had one), so a typical run of
20 000 paths (seeds 7 and 8 below) saw none of them and reported 8.0e-5 +- 3.3e-6 where bidirectional gives
1.32e-4 (z = -11), and the others reported errors of 45%. The walk now scores the emission at every collision
(one collision kept by reservoir sampling, weighted by their number): every walk emits, and the estimate agrees.

The reference is the bidirectional estimator (independent code: the forward walk with next-event estimation to
the aperture, validated against forward in tests/simulator/test_bidirectional.py).
"""

from __future__ import annotations

import math

import pytest

from simulator import simulate


def _scene(estimator: str, photons: int, seed: int) -> dict:
    return {
        "geometry": {"kind": "cuvette", "inner_size_cm": [1.3, 0.6, 1.4], "wall_thickness_cm": 0.05, "n_wall": 1.6,
                     "n_medium": 1.33},
        "medium": {"scattering_per_cm": 6.0, "anisotropy": 0.0, "fluorophores": [{
            "name": "dye", "concentration_M": 5e-7, "quantum_yield": 0.6,
            "extinction": {"wavelength_nm": [540.0, 570.0, 600.0], "per_M_per_cm": [0.0, 3e4, 0.0]},
            "emission": {"wavelength_nm": [575.0, 600.0, 645.0], "relative": [0.0, 1.0, 0.0]}}]},
        "source": {"kind": "pencil", "wavelength_nm": 570.0},
        "detectors": [{"name": "cone", "face": "+y", "aperture_radius_cm": 0.5, "acceptance_half_angle_deg": 10.0}],
        "spectral_grid": {"start_nm": 570.0, "stop_nm": 650.0, "step_nm": 10.0},
        "max_fluorescence_events": 1, "estimator": estimator, "photons": photons, "seed": seed,
        "chunk_photons": 2000,
    }


@pytest.fixture(scope="module")
def reference():
    return simulate(_scene("bidirectional", 200_000, 1), threads=1).detectors["cone"]


@pytest.mark.parametrize("seed", [7, 8])
def test_dilute_dye_narrow_cone_agrees_with_bidirectional(reference, seed):
    """At the two seeds whose runs missed the rare light-side paths before the fix: within 4 sigma of the
    bidirectional estimate, with a relative error below 30% (it was 2.5% there, and 45% at the other seeds)."""
    p = simulate(_scene("path_fluorescence", 20_000, seed), threads=1).detectors["cone"]
    b = reference
    z = (p.fluorescence_total - b.fluorescence_total) / math.hypot(p.fluorescence_total_stderr,
                                                                   b.fluorescence_total_stderr)
    assert abs(z) < 4.0, (p.fluorescence_total, p.fluorescence_total_stderr, b.fluorescence_total, z)
    assert 0.0 < p.fluorescence_total_stderr < 0.3 * p.fluorescence_total
