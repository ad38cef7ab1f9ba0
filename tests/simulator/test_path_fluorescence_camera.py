"""Cameras in the path-fluorescence estimator (simulator/estimators/path_camera.py, kernels/path_camera.py).

References: the forward camera (validated in test_camera.py) and light tracing (test_light_tracing.py) on a turbid
walled cuvette used nowhere else, seen obliquely (two faces); for the clear cube, the closed-form Beer-Lambert
quadrature of test_light_tracing.py (an integral nobody here simulated). The estimator renders fluorescence only,
so it is compared with the others' fluorescence images.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from test_light_tracing import _clear_cube, _quadrature_image  # the clear cube and its per-pixel quadrature
from typer.testing import CliRunner

import simulator.estimators.light_tracing as light_tracing_module
from simulator import simulate
from simulator.camera import BLOCK_PX
from simulator.cli import app
from simulator.estimators import light_tracing
from simulator.estimators.path_camera import PIXEL_STREAM, run_path_camera
from simulator.lower import lower_scene
from simulator.scene import Scene


def _cuvette(photons: int, estimator: str, seed: int, **extra) -> dict:
    """A walled, scattering, fluorescent cuvette (2e-5 M dye, mus 12 cm^-1) seen obliquely across two faces
    (-x and +y), its beam 0.1 cm wide along +x."""
    scene = {
        "geometry": {"kind": "cuvette", "inner_size_cm": [1.2, 1.0, 1.6], "wall_thickness_cm": 0.12,
                     "n_wall": 1.5, "n_medium": 1.34},
        "medium": {"scattering_per_cm": 12.0, "anisotropy": 0.6, "absorption_per_cm": 0.05, "fluorophores": [{
            "name": "dye", "concentration_M": 2e-5, "quantum_yield": 0.8,
            "extinction": {"wavelength_nm": [430.0, 480.0, 520.0, 540.0], "per_M_per_cm": [1e4, 3e4, 1e4, 0.0]},
            "emission": {"wavelength_nm": [500.0, 550.0, 620.0], "relative": [0.0, 1.0, 0.0]},
        }]},
        "source": {"kind": "beam", "radius_cm": 0.1, "wavelength_nm": 480.0},
        "detectors": [
            {"kind": "camera", "name": "cam", "position_cm": [-3.5, 5.0, 0.0], "look_at_cm": [0.0, 0.0, 0.0],
             "fov_deg": 26.0, "pixels": [24, 16], "lens_radius_cm": 0.8, "band_nm": 20.0},
        ],
        "spectral_grid": {"start_nm": 400.0, "stop_nm": 660.0, "step_nm": 5.0},
        "max_fluorescence_events": 1,
        "photons": photons, "chunk_photons": 1000, "seed": seed, "estimator": estimator,
    }
    scene.update(extra)
    return scene


def _blocks(per_pixel: np.ndarray) -> np.ndarray:
    h, w = per_pixel.shape[-2:]
    hb, wb = -(-h // BLOCK_PX), -(-w // BLOCK_PX)
    pad = np.zeros((*per_pixel.shape[:-2], hb * BLOCK_PX, wb * BLOCK_PX))
    pad[..., :h, :w] = per_pixel
    return pad.reshape(*per_pixel.shape[:-2], hb, BLOCK_PX, wb, BLOCK_PX).sum(axis=(-3, -1))


def _light_tracing_fluorescence(scene_dict: dict):
    """Light tracing's result and its fluorescence-only 8 x 8 blocks with their errors (an extra per-chunk
    grouping: light tracing's own blocks hold the elastic light too)."""
    scene = Scene.model_validate(scene_dict)
    ki = lower_scene(scene)
    w, h, nb = (int(v) for v in ki.cam_shape[0])
    original = light_tracing_module.image_groupings

    def with_fluorescence_blocks(scene, ki):
        groups = original(scene, ki)

        def fl_blocks(rows):
            per_pixel = rows[:, : 2 * w * h * nb].reshape(rows.shape[0], h, w, nb, 2)[..., 1].sum(axis=3)
            return _blocks(per_pixel).reshape(rows.shape[0], -1)

        groups["fl_blocks"] = (fl_blocks, _blocks(np.zeros((h, w))).size)
        return groups

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(light_tracing_module, "image_groupings", with_fluorescence_blocks)
        tally = light_tracing.run_light_tracing(scene, ki, photons=scene.photons, seed=scene.seed,
                                                chunk_photons=scene.chunk_photons)
    res = light_tracing.result_fields(scene, ki, tally)["cameras"]["cam"]
    mean, se = tally.group("fl_blocks")
    shape = (-(-h // BLOCK_PX), -(-w // BLOCK_PX))
    return res, mean.reshape(shape), se.reshape(shape)


@pytest.fixture(scope="module")
def turbid():
    pf = simulate(_cuvette(24_000, "path_fluorescence", 5), threads=1)
    lt, lt_blocks, lt_blocks_se = _light_tracing_fluorescence(_cuvette(24_000, "light_tracing", 6))
    fwd = simulate(_cuvette(300_000, "forward", 7, chunk_photons=16384), threads=1)
    return pf, (lt, lt_blocks, lt_blocks_se), fwd


def test_blocks_and_bands_agree_with_light_tracing(turbid):
    pf, (lt, lt_blocks, lt_blocks_se), _ = turbid
    cam = pf.cameras["cam"]
    assert cam.estimator == "path_fluorescence"
    assert np.array_equal(cam.counts, cam.fluorescence_counts)  # fluorescence only
    n = cam.launched_photons
    # every 8 x 8 block holding >= 2% of the brightest block
    ok = lt_blocks >= 0.02 * lt_blocks.max()
    z = (cam.block_counts[ok] - lt_blocks[ok]) / np.hypot(cam.block_counts_stderr[ok], lt_blocks_se[ok])
    assert ok.sum() >= 4 and np.max(np.abs(z)) < 4.0, z
    # the block sums are the image's
    assert abs(cam.block_counts.sum() - cam.counts.sum() / n) < 1e-12 * cam.counts.sum() / n
    # every band holding >= 1% of the fluorescence
    widths = np.diff(cam.band_edges_nm)
    a, b = np.asarray(cam.fluorescence_photons_per_nm) * widths, np.asarray(lt.fluorescence_photons_per_nm) * widths
    se = np.hypot(cam.fluorescence_photons_per_nm_stderr, lt.fluorescence_photons_per_nm_stderr) * widths
    okb = b >= 0.01 * b.sum()
    assert okb.sum() >= 4 and np.max(np.abs((a - b)[okb] / se[okb])) < 4.0, (a - b)[okb] / se[okb]
    z_total = (cam.fluorescence_total - lt.fluorescence_total) / math.hypot(cam.fluorescence_total_stderr,
                                                                            lt.fluorescence_total_stderr)
    assert abs(z_total) < 4.0, z_total


def test_total_equals_forward_flux_through_the_lens(turbid):
    pf, _, fwd = turbid
    cam, f = pf.cameras["cam"], fwd.cameras["cam"]
    for a, b in (("fluorescence_total", "fluorescence_total_stderr"), ("total", "total_stderr")):
        fa, fb = ("fluorescence_total", "fluorescence_total_stderr")  # the forward camera's fluorescence
        z = (getattr(cam, a) - getattr(f, fa)) / math.hypot(getattr(cam, b), getattr(f, fb))
        assert abs(z) < 4.0, (a, getattr(cam, a), getattr(f, fa), z)
    # both families carry part of the image (the pixel side: twice-scattered excitation outside the tube)
    share = pf.work["camera_pixel_side_share"]
    assert 0.02 < share < 0.6, share
    # half the photons are pixel-side paths, a whole number per pixel that can see the cuvette
    per_pixel = pf.work["pixel_side_paths_per_pixel"]
    assert per_pixel >= 2 and pf.work["pixel_side_paths"] <= 12_000
    assert pf.work["pixel_side_paths"] % per_pixel == 0 and pf.work["pixel_side_paths"] > 12_000 - 2 * per_pixel * 24


def test_per_pixel_errors_spread_against_light_tracing(turbid):
    """z-scores of the cells (pixel x band) that both estimate to better than 30%: their spread is that of a
    standard normal (0.7-1.4) when both estimators' per-pixel errors are right."""
    pf, (lt, _, _), _ = turbid
    a, b = pf.cameras["cam"], lt
    ma, sa = a.fluorescence_counts / a.launched_photons, a.fluorescence_counts_stderr / a.launched_photons
    mb, sb = b.fluorescence_counts / b.launched_photons, b.fluorescence_counts_stderr / b.launched_photons
    ok = (ma > 0) & (mb > 0) & (sa < 0.3 * ma) & (sb < 0.3 * mb)
    z = (ma[ok] - mb[ok]) / np.hypot(sa[ok], sb[ok])
    assert ok.sum() >= 30, ok.sum()
    assert 0.7 < float(np.std(z)) < 1.4, (ok.sum(), float(np.std(z)), float(np.mean(z)))
    assert abs(float(np.mean(z))) < 4.0 / math.sqrt(ok.sum()) + 0.3


def test_clear_medium_pixel_side_adds_nothing_and_lit_pixels_match_quadrature():
    scene = dict(_clear_cube(40_000), estimator="path_fluorescence", max_fluorescence_events=1)
    res = simulate(scene, threads=1)
    cam = res.cameras["cam"]
    assert res.work["pixel_side_paths"] == 0 and res.work["camera_pixel_side_share"] == 0.0
    expected = _quadrature_image(Scene.model_validate(scene))
    n = cam.launched_photons
    got = cam.counts.sum(axis=2) / n
    se = np.sqrt((cam.fluorescence_counts_stderr**2).sum(axis=2)) / n
    # the quadrature's bound, as in test_light_tracing.py: node doubling moved lit pixels by <= 1.5e-3 relative
    q = 3e-3
    lit = expected >= 0.01 * expected.max()
    z = (np.abs(got[lit] - expected[lit]) - q * expected[lit]) / se[lit]
    assert lit.sum() >= 20 and np.max(z) < 4.0, z
    assert abs(cam.total - expected.sum()) < 4.0 * cam.total_stderr + q * expected.sum()
    assert got[expected == 0.0].sum() == 0.0


def test_bit_identical_at_any_thread_count_and_batch():
    raw = _cuvette(4_000, "path_fluorescence", 9, chunk_photons=500)
    raw["detectors"].append({"kind": "camera", "name": "cam2", "position_cm": [0.0, -4.0, 3.0],  # a second camera
                             "look_at_cm": [0.0, 0.0, 0.0], "fov_deg": 30.0, "pixels": [10, 12], "lens_radius_cm": 0.5,
                             "band_nm": 40.0})
    scene = Scene.model_validate(raw)
    ki = lower_scene(scene)
    tallies = [run_path_camera(scene, ki, photons=scene.photons, seed=scene.seed, chunk_photons=500, threads=t,
                               batch_chunks=b) for t, b in ((1, 1), (2, 4))]
    a, b = tallies
    assert a.image.sum() > 0 and a.pixel is not None and a.pixel.paths > 0
    assert np.array_equal(a.image, b.image) and np.array_equal(a.image_sq, b.image_sq)
    for name, g in a.groupings.items():
        assert np.array_equal(g.total, b.groupings[name].total) and np.array_equal(g.sq, b.groupings[name].sq)
    for k in range(len(scene.cameras)):
        assert np.array_equal(a.pixel.cell_sum[k], b.pixel.cell_sum[k])
        assert np.array_equal(a.pixel.pix_sq[k], b.pixel.pix_sq[k])
        assert a.pixel.cell_sum[k].sum() > 0
    assert PIXEL_STREAM > 2**40  # beyond the scenery's streams


def test_face_detectors_and_scenery_beside_a_camera():
    """A face detector in a camera scene keeps the path estimator's spectrum (against a run without the camera,
    within 4 sigma), and the scenery's camera paths are added to the image."""
    side = {"name": "side", "face": "+y", "aperture_radius_cm": 0.3}
    with_cam = _cuvette(8_000, "path_fluorescence", 13)
    with_cam["detectors"] = [*with_cam["detectors"], side]
    with_cam["scenery"] = {"environment": {"radiance": 0.2}, "samples_per_pixel": 2}
    alone = dict(_cuvette(8_000, "path_fluorescence", 14), detectors=[side])
    a, b = simulate(with_cam, threads=1), simulate(alone, threads=1)
    da, db = a.detectors["side"], b.detectors["side"]
    assert da.total > 0 and abs(da.total - db.total) < 4.0 * math.hypot(da.total_stderr, db.total_stderr)
    cam = a.cameras["cam"]
    assert cam.scenery_radiance is not None and a.work["camera_paths"] > 0
    assert cam.counts.sum() > 0 and "path_fluorescence" in a.model_dump_json()


@pytest.mark.parametrize(("change", "expected"), [
    pytest.param({"photons": 1000}, "photons: estimator 'path_fluorescence' with cameras", id="too_few_photons"),
    pytest.param({"geometry": {"kind": "slab", "thickness_cm": 1.0, "n_medium": 1.33}, "detectors": [
        {"kind": "camera", "name": "cam", "position_cm": [0.0, 0.0, 5.0], "look_at_cm": [0.0, 0.0, 0.0],
         "fov_deg": 30.0, "pixels": [8, 8]}]}, "geometry kind 'slab'", id="slab"),
    pytest.param({"max_fluorescence_events": 2}, "max_fluorescence_events", id="events"),
    pytest.param({"medium": {"solvent": "water", "raman": True}}, "medium.raman", id="raman"),
])
def test_bad_path_camera_scene_exits_2(tmp_path, change, expected):
    scene = _cuvette(2000, "path_fluorescence", 1)
    scene.update(change)
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    result = CliRunner().invoke(app, ["simulate", str(path)])
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output and expected in result.output, result.output


@pytest.mark.slow
def test_turbid_blocks_agree_with_forward():
    """Every 8 x 8 block and every band with >= 200 forward fluorescence photons (1.5e6 forward photons)."""
    pf = simulate(_cuvette(80_000, "path_fluorescence", 11), threads=1)
    fwd = simulate(_cuvette(1_500_000, "forward", 12, chunk_photons=16384), threads=1)
    cam, f = pf.cameras["cam"], fwd.cameras["cam"]
    n = f.launched_photons
    fb = _blocks(f.fluorescence_counts.sum(axis=2).astype(float))
    ok = fb >= 200
    z = (cam.block_counts[ok] - fb[ok] / n) / np.hypot(cam.block_counts_stderr[ok], np.sqrt(fb[ok]) / n)
    assert ok.sum() >= 4 and np.max(np.abs(z)) < 4.0, z
    widths = np.diff(f.band_edges_nm)
    bf = np.asarray(f.fluorescence_photons_per_nm) * widths
    bp = np.asarray(cam.fluorescence_photons_per_nm) * widths
    se = np.hypot(f.fluorescence_photons_per_nm_stderr, cam.fluorescence_photons_per_nm_stderr) * widths
    okb = bf * n >= 200
    assert okb.sum() >= 4 and np.max(np.abs((bp - bf)[okb] / se[okb])) < 4.0
    z_total = (cam.total - f.fluorescence_total) / math.hypot(cam.total_stderr, f.fluorescence_total_stderr)
    assert abs(z_total) < 4.0, z_total


def _dilute_figure2_like(photons: int, estimator: str, seed: int) -> dict:
    """A Figure 2-like dilute, strongly scattering cuvette (1 x 1 x 3 cm, glass walls, EGFP-like dye 6e-6 M,
    mus 30 cm^-1, g 0.8), beam up the long axis, camera seeing the side and the top."""
    return {
        "geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 3.0], "wall_thickness_cm": 0.125,
                     "n_wall": 1.5, "n_medium": 1.33},
        "medium": {"scattering_per_cm": 30.0, "anisotropy": 0.8, "fluorophores": [{
            "name": "egfp", "concentration_M": 6e-6, "quantum_yield": 0.6,
            "extinction": {"wavelength_nm": [440.0, 488.0, 500.0, 520.0], "per_M_per_cm": [1e4, 5.5e4, 3e4, 0.0]},
            "emission": {"wavelength_nm": [490.0, 509.0, 560.0, 620.0], "relative": [0.0, 1.0, 0.3, 0.0]},
        }]},
        "source": {"kind": "beam", "radius_cm": 0.05, "wavelength_nm": 488.0, "face": "-z"},
        "detectors": [
            {"kind": "camera", "name": "cam", "position_cm": [0.0, 9.0, 3.0], "look_at_cm": [0.0, 0.0, 0.0],
             "fov_deg": 24.0, "pixels": [16, 32], "lens_radius_cm": 1.0, "band_nm": 20.0},
        ],
        "spectral_grid": {"start_nm": 440.0, "stop_nm": 640.0, "step_nm": 5.0},
        "max_fluorescence_events": 1,
        "photons": photons, "chunk_photons": 2000 if estimator != "forward" else 16384, "seed": seed,
        "estimator": estimator,
    }


@pytest.mark.slow
def test_dilute_scattering_cuvette_agrees_with_light_tracing():
    pf = simulate(_dilute_figure2_like(60_000, "path_fluorescence", 21), threads=1)
    lt, lt_blocks, lt_blocks_se = _light_tracing_fluorescence(_dilute_figure2_like(40_000, "light_tracing", 22))
    cam = pf.cameras["cam"]
    ok = lt_blocks >= 0.02 * lt_blocks.max()
    z = (cam.block_counts[ok] - lt_blocks[ok]) / np.hypot(cam.block_counts_stderr[ok], lt_blocks_se[ok])
    assert ok.sum() >= 4 and np.max(np.abs(z)) < 4.0, z
    z_total = (cam.total - lt.fluorescence_total) / math.hypot(cam.total_stderr, lt.fluorescence_total_stderr)
    assert abs(z_total) < 4.0, z_total
    # the pixel side carries little here (0.45% measured: with cameras the tube is 10% of the smallest inner
    # dimension, 3 mean free paths), but it is run and adds
    assert pf.work["camera_pixel_side_share"] > 0.0 and pf.work["pixel_side_paths"] > 0


def test_time_budget_bounds_the_pixel_side():
    """With a time budget and far more photons than it allows, the pixel side (which cannot stop part-way) gets
    as many paths as the light side ran, not half of ``photons`` (bench/agreement.py's camera runs once asked for
    5e8 pixel paths here)."""
    scene = _cuvette(10**9, "path_fluorescence", 21)
    scene["time_budget_s"] = 1.0
    r = simulate(scene, threads=1)
    assert r.stopping.reason == "time_budget"
    pixel = int(r.work["pixel_side_paths"])
    assert 0 < pixel <= r.provenance.photons - pixel < 10**8
    assert r.work["pixel_side_paths_per_pixel"] >= 2  # every pixel keeps its own samples (and their error)
    assert r.cameras["cam"].fluorescence_total > 0
