"""The detector-side kernel (simulator/kernels/path_fluorescence.py) against the forward estimator.

Only the clear (non-scattering) walled cuvette is asserted here: there every detected fluorescence photon was
excited by the ballistic beam, so the kernel's light-side half carries the whole signal, with bounded weights.
In scattering media the detector-side half is unbiased but its variance is heavy-tailed near a pencil beam
(docs/estimators.md), so it is not yet exposed through ``simulate()`` and not asserted.
"""

import math

import numpy as np

from simulator import Scene, simulate
from simulator.kernels.path_fluorescence import run_path_chunks
from simulator.lower import lower_scene
from simulator.seeding import chunk_states

DYE = {"name": "dye", "concentration_M": 2e-5, "quantum_yield": 0.8,
       "extinction": {"wavelength_nm": [400.0, 500.0], "per_M_per_cm": [5e4, 5e4]},
       "emission": {"wavelength_nm": [520.0, 560.0, 600.0], "relative": [0.0, 1.0, 0.0]}}
SCENE = {"geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.0], "wall_thickness_cm": 0.1, "n_wall": 1.5,
                      "n_medium": 1.33},
         "medium": {"fluorophores": [DYE]}, "source": {"kind": "pencil", "wavelength_nm": 450.0},
         "detectors": [{"name": "side", "face": "+y"}, {"name": "front", "face": "-x"},
                       {"name": "back", "face": "+x", "aperture_radius_cm": 0.3}],
         "spectral_grid": {"start_nm": 400, "stop_nm": 650, "step_nm": 5}, "max_fluorescence_events": 1}


def _path_estimate(scene: Scene, n_adjoint: int, n_ballistic: int, chunks: int = 8, seed: int = 5):
    ki = lower_scene(scene)
    nf = ki.quantum_yield.shape[0]
    f = np.diff(np.concatenate((np.zeros((nf, 1)), ki.emission_cdf), axis=1), axis=1)
    pdf = f.mean(axis=0)
    pdf /= pdf.sum()
    cdf = np.cumsum(pdf)
    cdf[-1] = 1.0
    etendue = []
    for d in scene.detectors:
        cos_c = 0.0 if d.acceptance_half_angle_deg >= 90 else math.cos(math.radians(d.acceptance_half_angle_deg))
        if d.aperture_radius_cm is None:
            axis = scene.face_index(d.face) >> 1
            a1, a2 = (axis + 1) % 3, (axis + 2) % 3
            area = (ki.outer_hi[a1] - ki.outer_lo[a1]) * (ki.outer_hi[a2] - ki.outer_lo[a2])
        else:
            area = math.pi * d.aperture_radius_cm**2
        n_out = ki.n_out[scene.face_index(d.face)]
        etendue.append(area * math.pi * (1 - cos_c**2) * n_out**2 / (4 * math.pi * ki.n_medium**2))
    na = np.full(chunks, n_adjoint // chunks, dtype=np.int64)
    nb = np.full(chunks, n_ballistic // chunks, dtype=np.int64)
    a, a2, b, b2, _ = run_path_chunks(ki, chunk_states(seed, 0, chunks), na, nb, pdf, cdf, np.asarray(etendue))
    n_a, n_b = na.sum(), nb.sum()
    mean = a.sum(0) / n_a + b.sum(0) / n_b
    var = ((a2.sum(0) / n_a - (a.sum(0) / n_a) ** 2) / n_a + (b2.sum(0) / n_b - (b.sum(0) / n_b) ** 2) / n_b)
    return mean, var


def test_clear_walled_cuvette_agrees_with_the_forward_estimator():
    scene = Scene.model_validate(SCENE)
    forward = simulate(SCENE, photons=1_000_000, seed=9)
    mean, var = _path_estimate(scene, n_adjoint=2_000, n_ballistic=160_000)
    step = scene.spectral_grid.step_nm
    for k, det in enumerate(scene.detectors):
        spd = forward.detectors[det.name]
        fw = np.asarray(spd.fluorescence_photons_per_nm) * step
        fw_var = (np.asarray(spd.fluorescence_photons_per_nm_stderr) * step) ** 2
        # band-integrated (the forward bins are multinomial: the band total's variance is p(1-p)/N)
        total_sigma = math.hypot(spd.fluorescence_total_stderr, math.sqrt(var[k].sum()))
        assert abs(mean[k].sum() - spd.fluorescence_total) < 4 * total_sigma, (det.name, mean[k].sum(),
                                                                             spd.fluorescence_total, total_sigma)
        # per 10 nm band (two 5 nm bins)
        for lo in range(0, fw.size - 1, 2):
            band = slice(lo, lo + 2)
            sigma = math.sqrt(fw_var[band].sum() + var[k][band].sum())
            if sigma > 0:
                assert abs(mean[k][band].sum() - fw[band].sum()) < 4 * sigma, (det.name, lo)
