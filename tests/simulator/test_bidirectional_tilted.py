"""Estimator ``bidirectional`` with a tilted collection axis (``detectors.N.axis``, a front-face fluorometer).

It was refused (exit 2) although the walk's own escapes test the tilted cone exactly as the forward kernel does
(simulator/kernels/bidirectional.py, the written-out ``detectors.detector_sees``): found by bench/agreement.py's
edge scenes. Such a detector now runs without next-event estimation (NEE's region assumes a cone about the face
normal), its estimate the walk's analog count; the plan says so. References: the forward estimator
(tests/simulator/test_instrument_front_face.py validates its tilted cones).
"""

from __future__ import annotations

import math

from simulator import simulate


def _scene(estimator: str, photons: int, seed: int, side: bool = True) -> dict:
    detectors = [{"name": "front30", "face": "-x", "aperture_radius_cm": 0.4, "acceptance_half_angle_deg": 15.0,
                  "axis": {"tilt_deg": 30.0, "toward": "+y"}}]
    if side:
        detectors.append({"name": "side_cone", "face": "+y", "aperture_radius_cm": 0.3,
                          "acceptance_half_angle_deg": 15.0})
    return {
        "geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.0], "wall_thickness_cm": 0.1, "n_wall": 1.5,
                     "n_medium": 1.33},
        "medium": {"scattering_per_cm": 5.0, "anisotropy": 0.6, "fluorophores": [{
            "name": "dye", "concentration_M": 2e-5, "quantum_yield": 0.7,
            "extinction": {"wavelength_nm": [400.0, 450.0, 500.0], "per_M_per_cm": [1e4, 3e4, 0.0]},
            "emission": {"wavelength_nm": [480.0, 530.0, 600.0], "relative": [0.0, 1.0, 0.0]}}]},
        "source": {"kind": "pencil", "wavelength_nm": 450.0},
        "detectors": detectors,
        "spectral_grid": {"start_nm": 440.0, "stop_nm": 600.0, "step_nm": 10.0},
        "max_fluorescence_events": 1, "estimator": estimator, "photons": photons, "seed": seed,
        "chunk_photons": 5000,
    }


def test_tilted_detector_runs_without_nee_and_agrees_with_forward():
    fwd = simulate(_scene("forward", 200_000, 3), threads=1)
    bid = simulate(_scene("bidirectional", 100_000, 4), threads=1)
    nee = {it.effect.split("'")[1]: it.modelled for it in bid.plan.items if it.effect.startswith("next-event")}
    assert nee == {"front30": False, "side_cone": True}
    for name in ("front30", "side_cone"):
        f, b = fwd.detectors[name], bid.detectors[name]
        assert f.fluorescence_total * 200_000 > 200, (name, f.fluorescence_total)
        for a, s in (("total", "total_stderr"), ("fluorescence_total", "fluorescence_total_stderr")):
            z = (getattr(b, a) - getattr(f, a)) / math.hypot(getattr(f, s), getattr(b, s))
            assert abs(z) < 4.0, (name, a, getattr(b, a), getattr(f, a), z)


def test_tilted_detector_alone_is_forward_bit_for_bit():
    """No detector gets NEE and there is no camera: bidirectional runs the forward estimator."""
    fwd = simulate(_scene("forward", 5_000, 3, side=False), threads=1)
    bid = simulate(_scene("bidirectional", 5_000, 3, side=False), threads=1)
    assert bid.detectors == fwd.detectors and bid.ledger == fwd.ledger
