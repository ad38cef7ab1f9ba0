"""The path estimator's light side with next-event estimation to narrow face detectors (issue 20).

The light side follows each emission at lambda_m by an analog walk; with a small aperture and a narrow acceptance
cone almost none of those walks reach the detector, so a typical run saw no light-side hit in most bands and
reported only the detector-side part of the band and its error (bench/agreement.py --edge, edge scene 3:
bidirectional - path up to +21 sigma, docs/estimators.md). The walk now makes bidirectional's NEE connections (the
same policy, geometry, power heuristic and roulette) from the emission vertex and every scattering.

The scene is used nowhere else: a cuvette 0.9 x 0.7 x 1.1 cm with 0.08 cm walls, a scattering medium and one dye,
a 0.12 cm aperture with a 7 degree cone on the +z face (NEE on) and the whole +y face (NEE off: its étendue is
above the policy's fraction). The references are independent code: the bidirectional estimator (the forward walk
with NEE, validated against forward in tests/simulator/test_bidirectional.py) and, in the slow test, the forward
estimator's analog counts.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from simulator import simulate


def _scene(estimator: str, photons: int, seed: int) -> dict:
    return {
        "geometry": {"kind": "cuvette", "inner_size_cm": [0.9, 0.7, 1.1], "wall_thickness_cm": 0.08, "n_wall": 1.47,
                     "n_medium": 1.34},
        "medium": {"scattering_per_cm": 3.0, "anisotropy": 0.4, "fluorophores": [{
            "name": "dye", "concentration_M": 3e-5, "quantum_yield": 0.5,
            "extinction": {"wavelength_nm": [440.0, 470.0, 500.0], "per_M_per_cm": [0.0, 2e4, 0.0]},
            "emission": {"wavelength_nm": [490.0, 520.0, 580.0], "relative": [0.0, 1.0, 0.0]}}]},
        "source": {"kind": "pencil", "wavelength_nm": 470.0},
        "detectors": [{"name": "pin", "face": "+z", "aperture_radius_cm": 0.12, "acceptance_half_angle_deg": 7.0},
                      {"name": "wide", "face": "+y"}],
        "spectral_grid": {"start_nm": 470.0, "stop_nm": 590.0, "step_nm": 10.0},
        "max_fluorescence_events": 1, "estimator": estimator, "photons": photons, "seed": seed,
        "chunk_photons": 2000,
    }


def _bands(det) -> tuple[np.ndarray, np.ndarray]:
    """Per-bin detected fluorescence (photons per launched photon) and standard errors."""
    step = det.wavelength_nm[1] - det.wavelength_nm[0]
    return (np.asarray(det.fluorescence_photons_per_nm) * step,
            np.asarray(det.fluorescence_photons_per_nm_stderr) * step)


@pytest.fixture(scope="module")
def bidirectional():
    return simulate(_scene("bidirectional", 60_000, 1), threads=1)


@pytest.fixture(scope="module")
def path():
    return simulate(_scene("path_fluorescence", 20_000, 2), threads=1)


def test_plan_says_which_detectors_get_nee(path):
    items = {i.effect: i.modelled for i in path.plan.items if "next-event" in i.effect}
    assert items == {"light side's next-event estimation to detector 'pin'": True,
                     "light side's next-event estimation to detector 'wide'": False}


def test_narrow_aperture_bands_agree_with_bidirectional(bidirectional, path):
    """Every 10 nm band holding 1% of the peak within 4 sigma, and the band total; the path estimator's reported
    error is not far below the difference (before NEE it was: z up to +21 on edge scene 3)."""
    for name in ("pin", "wide"):
        b, sb = _bands(bidirectional.detectors[name])
        p, sp = _bands(path.detectors[name])
        lit = b > 0.01 * b.max()
        assert lit.sum() >= 4
        z = (p[lit] - b[lit]) / np.hypot(sp[lit], sb[lit])
        assert np.all(np.abs(z) < 4.0), (name, z)
        pd, bd = path.detectors[name], bidirectional.detectors[name]
        zt = (pd.fluorescence_total - bd.fluorescence_total) / math.hypot(pd.fluorescence_total_stderr,
                                                                          bd.fluorescence_total_stderr)
        assert abs(zt) < 4.0, (name, zt)
        assert 0.0 < pd.fluorescence_total_stderr < 0.2 * pd.fluorescence_total


@pytest.mark.slow
def test_narrow_aperture_agrees_with_forward_and_reports_its_spread():
    """Slow: per band against forward's analog counts (3e6 photons: ~200 counts in 'pin'), and over 40 seeds the
    spread of the path estimator's band total over its RMS reported error within 0.7-1.4 (the reported error is
    honest; before NEE most runs reported the detector side's error only).

    What remains heavy-tailed is the light-side escapes NEE cannot make (a Fresnel reflection after the last
    vertex), at forward weight 1: about one run of 20 000 paths in 60 has one (``work``'s
    light_side_forward_only_hits), and that run's own error grows to ~18% with it (docs/estimators.md)."""
    fwd = simulate(_scene("forward", 3_000_000, 3), threads=1).detectors["pin"]
    totals, errors = [], []
    for seed in range(10, 50):
        d = simulate(_scene("path_fluorescence", 20_000, seed), threads=1).detectors["pin"]
        totals.append(d.fluorescence_total)
        errors.append(d.fluorescence_total_stderr)
        if seed == 10:
            f, sf = _bands(fwd)
            p, sp = _bands(d)
            lit = f > 0.05 * f.max()
            z = (p[lit] - f[lit]) / np.hypot(sp[lit], sf[lit])
            assert np.all(np.abs(z) < 4.0), z
    rms = math.sqrt(float(np.mean(np.square(errors))))
    ratio = float(np.std(totals, ddof=1)) / rms
    assert 0.7 < ratio < 1.4, (ratio, totals, errors)
    z = (np.mean(totals) - fwd.fluorescence_total) / math.hypot(rms / math.sqrt(len(totals)),
                                                                fwd.fluorescence_total_stderr)
    assert abs(z) < 4.0, z


def test_narrow_aperture_beside_a_camera_keeps_nee(bidirectional):
    """In a scene with a camera the light side's emission walk (simulator/kernels/path_camera.py) makes the same
    NEE to the face detectors: 'pin' agrees with bidirectional per band and in total within 4 sigma, with a
    reported error that is not collapsed."""
    scene = _scene("path_fluorescence", 40_000, 3)
    scene["detectors"] = [*scene["detectors"], {
        "kind": "camera", "name": "cam", "position_cm": [4.0, 1.0, 0.5], "look_at_cm": [0.0, 0.0, 0.0],
        "fov_deg": 25.0, "pixels": [8, 8], "lens_radius_cm": 0.5}]
    path = simulate(scene, threads=1)
    items = {i.effect: i.modelled for i in path.plan.items if "next-event" in i.effect}
    assert items["light side's next-event estimation to detector 'pin'"] is True
    assert path.work["light_side_nee_connections"] > 0
    b, sb = _bands(bidirectional.detectors["pin"])
    p, sp = _bands(path.detectors["pin"])
    lit = b > 0.01 * b.max()
    z = (p[lit] - b[lit]) / np.hypot(sp[lit], sb[lit])
    assert lit.sum() >= 4 and np.all(np.abs(z) < 4.0), z
    pd, bd = path.detectors["pin"], bidirectional.detectors["pin"]
    zt = (pd.fluorescence_total - bd.fluorescence_total) / math.hypot(pd.fluorescence_total_stderr,
                                                                      bd.fluorescence_total_stderr)
    assert abs(zt) < 4.0 and 0.0 < pd.fluorescence_total_stderr < 0.2 * pd.fluorescence_total, zt
    assert path.cameras["cam"].counts.sum() > 0
