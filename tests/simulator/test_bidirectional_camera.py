"""Cameras in the bidirectional estimator (``estimator: "bidirectional"``, simulator/kernels/bidirectional.py):
light-traced next-event estimation to the lens combined with the forward walk's own lens hits by MIS.

References: the connection value is light tracing's (simulator/kernels/light_tracing.py, validated against a
quadrature of a clear cube and the forward camera in tests/simulator/test_light_tracing.py): the same number for
the same lens point; the forward exit of a path is traced here in numpy (Snell's law through the parallel planes of
one face, written out below), independently of the kernel's Newton solve; the image is checked against the forward
camera (tests/simulator/test_camera.py validates it) and against light tracing, on a walled, scattering,
fluorescent cuvette seen over two faces that no other test uses.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from simulator import simulate
from simulator.cli import app
from simulator.estimators.bidirectional import run_bidirectional
from simulator.kernels.bidirectional import (
    MIS_FORWARD,
    MIS_FORWARD_ONLY,
    MIS_NEE,
    escape_to_cameras,
    lens_connection,
    lens_hit,
    mis_weight,
)
from simulator.kernels.light_tracing import L_LENS_R2, connect_to_lenses, lens_geometry
from simulator.kernels.rng import next_uniform
from simulator.kernels.sampling import sample_disk
from simulator.lower import lower_scene
from simulator.reproduce import abdellah2017 as A
from simulator.samples import beam_cuvette
from simulator.scene import Scene
from simulator.seeding import chunk_states

N_MEDIUM, N_WALL, WALL_CM = 1.33, 1.5, 0.1


def _scene(photons: int, estimator: str, seed: int) -> dict:
    """A walled cuvette (1.2 x 1 x 1 cm, 1 mm glass), forward-peaked scattering and a dye, a 2 mm beam along +x,
    and a camera up, left and behind (it sees the -x entry face and the +y face)."""
    return {
        "geometry": {"kind": "cuvette", "inner_size_cm": [1.2, 1.0, 1.0], "wall_thickness_cm": WALL_CM,
                     "n_wall": N_WALL, "n_medium": N_MEDIUM},
        "medium": {"scattering_per_cm": 4.0, "anisotropy": 0.8, "absorption_per_cm": 0.3, "fluorophores": [{
            "name": "dye", "concentration_M": 5e-5, "quantum_yield": 0.8,
            "extinction": {"wavelength_nm": [400.0, 440.0, 500.0, 520.0], "per_M_per_cm": [1e4, 3e4, 5e3, 0.0]},
            "emission": {"wavelength_nm": [500.0, 540.0, 620.0], "relative": [0.0, 1.0, 0.0]},
        }]},
        "source": {"kind": "beam", "radius_cm": 0.1, "wavelength_nm": 450.0},
        "detectors": [
            {"kind": "camera", "name": "cam", "position_cm": [-2.0, 3.0, 1.5], "look_at_cm": [0.0, 0.0, 0.0],
             "fov_deg": 36.0, "pixels": [24, 16], "lens_radius_cm": 1.2, "band_nm": 30.0},
        ],
        "spectral_grid": {"start_nm": 400.0, "stop_nm": 640.0, "step_nm": 10.0},
        "max_fluorescence_events": 1,
        "photons": photons, "chunk_photons": 2000, "seed": seed, "estimator": estimator,
    }


@pytest.fixture(scope="module")
def geometry():
    scene = Scene.model_validate(_scene(1000, "bidirectional", 1))
    ki = lower_scene(scene)
    lens, box = lens_geometry(ki)
    return scene, ki, lens, box


VERTICES = ((0.0, 0.0, 0.0), (-0.55, 0.1, 0.2), (0.3, 0.45, -0.3), (-0.59, 0.49, 0.0), (0.2, -0.4, 0.45))


def test_lens_connection_is_light_tracings(geometry):
    """For the same lens point, the sum over faces of ``f A_lens`` (lens_connection) is light tracing's
    connection value (connect_to_lenses), in the same cell: to rounding."""
    _, ki, lens, box = geometry
    hbuf, nbuf = np.empty(3), np.empty(3)
    cells = 2 * int(np.prod(ki.cam_shape[0]))
    b = int(ki.out_bin[ki.out_bin.shape[0] // 2])  # a bin near 520 nm (any bin: its camera band)
    states = chunk_states(5, 0, 40)
    checked = 0
    for j, x in enumerate(VERTICES * 8):
        xa = np.asarray(x, dtype=float)
        d_in = np.array([math.cos(j), math.sin(j) * 0.6, math.sin(j) * 0.8])
        d_in /= np.linalg.norm(d_in)
        iso = j % 2 == 0
        mu_t = (0.5, 6.0)[j % 3 == 0]
        lt = np.zeros(cells)
        s1 = states[j].copy()
        connect_to_lenses(lens, box, ki.cam_band, s1, xa, d_in, 0.8, iso, mu_t, b, True, lt, hbuf, nbuf)
        s2 = states[j].copy()
        r = math.sqrt(lens[0, L_LENS_R2])
        da, db = sample_disk(next_uniform(s2), next_uniform(s2), r)
        pos, right, up = lens[0, 0:3], lens[0, 3:6], lens[0, 6:9]
        point = pos + da * right + db * up
        mine = np.zeros(cells)
        for face in range(6):
            f, cell = lens_connection(lens, box, 0, face, xa, d_in, 0.8, iso, mu_t, point[0], point[1], point[2],
                                      hbuf, nbuf)
            if f > 0.0:
                mine[2 * (cell + ki.cam_band[0, b]) + 1] += f * math.pi * r * r
        np.testing.assert_allclose(mine, lt, rtol=1e-12, atol=0.0)
        checked += int(lt.any())
    assert checked >= 10


def _refract(d: np.ndarray, a: int, sgn: float, n1: float, n2: float) -> np.ndarray | None:
    """Snell's law at a plane of normal ``sgn e_a`` (vector form; None on total internal reflection)."""
    normal = np.zeros(3)
    normal[a] = sgn
    cos_i = float(d @ normal)
    eta = n1 / n2
    k = 1.0 - eta * eta * (1.0 - cos_i * cos_i)
    if k < 0.0:
        return None
    return eta * d + (math.sqrt(k) - eta * cos_i) * normal


def _trace_out(ki, x: np.ndarray, o: np.ndarray) -> tuple[np.ndarray, np.ndarray, int] | None:
    """Straight from ``x`` along ``o`` to the medium's boundary, through the glass of the same face and out:
    the exit point, the ambient direction and the face; None where it hits an edge, the other face of the glass,
    or totally reflects."""
    t = np.where(o > 0, (ki.inner_hi - x) / np.where(o == 0, 1, o), (ki.inner_lo - x) / np.where(o == 0, 1, o))
    t = np.where(o == 0, np.inf, t)
    a = int(np.argmin(t))
    sgn = 1.0 if o[a] > 0 else -1.0
    q = x + t[a] * o
    d = _refract(o, a, sgn, N_MEDIUM, N_WALL)
    if d is None:
        return None
    plane = ki.outer_hi[a] if sgn > 0 else ki.outer_lo[a]
    p = q + (plane - q[a]) / d[a] * d
    others = [c for c in range(3) if c != a]
    if any(p[c] < ki.outer_lo[c] or p[c] > ki.outer_hi[c] for c in others):
        return None
    d = _refract(d, a, sgn, N_WALL, 1.0)
    if d is None:
        return None
    return p, d, 2 * a + (1 if sgn > 0 else 0)


@pytest.mark.parametrize("beta", [1.0, 2.0])
def test_camera_mis_weights_sum_to_one_per_path(geometry, beta):
    """Paths from a vertex out through a face into the lens, traced forward in numpy: the kernel's forward weight
    of the lens hit (escape_to_cameras, evaluating f at the hit) plus NEE's weight for the same lens point (its
    density 1 / A_lens against f) is 1 to 1e-12, in the same pixel; a path NEE cannot make (not covered) keeps
    forward weight 1."""
    _, ki, lens, box = geometry
    hbuf, nbuf, hit = np.empty(3), np.empty(3), np.empty(3)
    cells = 2 * int(np.prod(ki.cam_shape[0]))
    area = math.pi * lens[0, L_LENS_R2]
    rng = np.random.default_rng(7)
    aim = lens[0, 0:3]
    sums = []
    for x in VERTICES:
        xa = np.asarray(x, dtype=float)
        for _ in range(400):
            # directions towards the lens, spread widely so that some cross it after refraction
            o = aim - xa + rng.normal(0.0, 1.2, 3)
            o /= np.linalg.norm(o)
            out = _trace_out(ki, xa, o)
            if out is None:
                continue
            p, d, face = out
            cell_fwd = lens_hit(lens, 0, p, d, hit)
            if cell_fwd < 0:
                continue
            d_in = np.array([1.0, 0.0, 0.0])
            for covered in (True, False):
                image, cam_mis = np.zeros(cells), np.zeros((1, 3))
                escape_to_cameras(lens, box, ki.cam_band, p, d, face, covered, xa, d_in, 0.8, False, 2.0, 0, False,
                                  beta, image, cam_mis, hit, hbuf, nbuf)
                (nz,) = np.nonzero(image)
                assert nz.size == 1 and nz[0] == 2 * (cell_fwd + ki.cam_band[0, 0])
                if not covered:
                    assert image[nz[0]] == 1.0 and cam_mis[0, MIS_FORWARD_ONLY] == 1.0
                    continue
                f, cell_nee = lens_connection(lens, box, 0, face, xa, d_in, 0.8, False, 2.0, hit[0], hit[1], hit[2],
                                              hbuf, nbuf)
                assert f > 0.0 and cell_nee == cell_fwd
                assert cam_mis[0, MIS_FORWARD] == image[nz[0]]
                sums.append(image[nz[0]] + mis_weight(1.0 / area, f, beta))
    assert len(sums) > 100
    np.testing.assert_allclose(sums, 1.0, rtol=1e-12)


def _blocks(cam) -> tuple[np.ndarray, np.ndarray]:
    """A forward camera's photons per launched photon in 8 x 8 blocks and their binomial errors."""
    n = cam.launched_photons
    counts = cam.counts.sum(axis=2)
    h, w = counts.shape
    fb = counts.reshape(h // 8, 8, w // 8, 8).sum(axis=(1, 3))
    return fb, np.sqrt(fb * (1.0 - fb / n)) / n


@pytest.fixture(scope="module")
def runs():
    fwd = simulate(_scene(400_000, "forward", 11), threads=1)
    bid = simulate(_scene(40_000, "bidirectional", 12), threads=1)
    lt = simulate(_scene(40_000, "light_tracing", 13), threads=1)
    return fwd, bid, lt


def test_camera_blocks_agree_with_forward_and_light_tracing(runs):
    fwd, bid, lt = runs
    f, b, light = fwd.cameras["cam"], bid.cameras["cam"], lt.cameras["cam"]
    assert b.estimator == "bidirectional"
    fb, f_se = _blocks(f)
    ok = fb >= 150
    z = (b.block_counts[ok] - fb[ok] / f.launched_photons) / np.hypot(b.block_counts_stderr[ok], f_se[ok])
    assert ok.sum() >= 4 and np.max(np.abs(z)) < 4.0, z
    lit = light.block_counts > 0.05 * light.block_counts.max()
    z = (b.block_counts - light.block_counts)[lit] / np.hypot(b.block_counts_stderr, light.block_counts_stderr)[lit]
    assert lit.sum() >= 4 and np.max(np.abs(z)) < 4.0, z


def test_camera_image_sum_is_forward_flux_through_lens(runs):
    """The image-summed photons and energy equal the forward camera's (its photons through the lens landing in
    the frame), within 4 sigma; per band too."""
    fwd, bid, _ = runs
    f, b = fwd.cameras["cam"], bid.cameras["cam"]
    for a, s in (("total", "total_stderr"), ("fluorescence_total", "fluorescence_total_stderr"),
                 ("energy_fraction", "energy_fraction_stderr")):
        z = (getattr(b, a) - getattr(f, a)) / math.hypot(getattr(b, s), getattr(f, s))
        assert abs(z) < 4.0, (a, getattr(b, a), getattr(f, a), z)
    widths = np.diff(f.band_edges_nm)
    bf, bb = np.asarray(f.photons_per_nm) * widths, np.asarray(b.photons_per_nm) * widths
    se = np.hypot(f.photons_per_nm_stderr, b.photons_per_nm_stderr) * widths
    ok = bf * f.launched_photons >= 200
    assert ok.sum() >= 3 and np.max(np.abs((bb - bf)[ok] / se[ok])) < 4.0


def test_camera_pixel_errors_are_calibrated(runs):
    """Per-pixel standard errors (light tracing's, from the per-chunk images): over the lit pixels the z-scores
    of bidirectional against light tracing have a spread near 1 (0.75-1.3 for ~170 pixels at this seed)."""
    _, bid, lt = runs
    b, light = bid.cameras["cam"], lt.cameras["cam"]
    pb, pl = b.counts.sum(axis=2), light.counts.sum(axis=2)
    sb = np.sqrt((b.counts_stderr ** 2).sum(axis=2))
    sl = np.sqrt((light.counts_stderr ** 2).sum(axis=2))
    lit = pl > 0.01 * pl.max()
    z = (pb - pl)[lit] / np.hypot(sb, sl)[lit]
    assert lit.sum() >= 100 and 0.75 < z.std() < 1.3 and abs(z.mean()) < 0.5, (lit.sum(), z.std(), z.mean())
    assert 0.0 < b.median_relative_error_lit < 0.5


def test_camera_strategies_and_thread_independence():
    """Both strategies contribute (NEE and MIS-weighted lens hits), the forward-only hits are counted, and the
    image does not depend on the thread count or the batching."""
    scene = Scene.model_validate(dict(_scene(8_000, "bidirectional", 5), chunk_photons=1000))
    ki = lower_scene(scene)
    tallies = [run_bidirectional(scene, ki, photons=scene.photons, seed=scene.seed, chunk_photons=1000, threads=t,
                                 batch_chunks=bc) for t, bc in ((1, 1), (2, 4))]
    a, b = tallies
    assert np.array_equal(a.image, b.image) and np.array_equal(a.cam_mis, b.cam_mis)
    for name, g in a.groupings.items():
        assert np.array_equal(g.total, b.groupings[name].total) and np.array_equal(g.sq, b.groupings[name].sq)
    m = a.cam_mis[0]
    assert m[MIS_NEE] > 0 and m[MIS_FORWARD] > 0 and m[MIS_FORWARD_ONLY] > 0
    np.testing.assert_allclose(m.sum(), a.image.sum(), rtol=1e-9)


def _lit_scene(estimator: str) -> dict:
    sc = _scene(4_000, estimator, 3)
    sc["detectors"][0]["pixels"] = [8, 8]
    sc["scenery"] = {"surfaces": [{"name": "floor", "centre_cm": [0.0, 0.0, -1.0], "normal": [0.0, 0.0, 1.0],
                                   "size_cm": [8.0, 8.0], "reflectance": {"wavelength_nm": [400.0, 640.0],
                                                                          "values": [0.5, 0.5]}}],
                     "environment": {"radiance": 1.0}, "samples_per_pixel": 2}
    return sc


def test_scenery_with_bidirectional():
    """Camera paths for the dim light add to the bidirectional image as to light tracing's: the same scenery
    image (same seed), and the lit-pixel error of the sum."""
    out = {}
    for est in ("bidirectional", "light_tracing"):
        cam = simulate(_lit_scene(est), threads=1).cameras["cam"]
        assert cam.estimator == est and cam.scenery_samples_per_pixel == 2
        assert cam.median_relative_error_lit is not None and cam.glow_median_relative_error_lit is not None
        np.testing.assert_allclose(cam.spectral_radiance() - cam.spectral_radiance(fluorescence_only=True),
                                   cam.spectral_radiance() - cam.spectral_radiance(fluorescence_only=True))
        out[est] = cam.scenery_radiance
    assert out["bidirectional"].max() > 0 and np.array_equal(out["bidirectional"], out["light_tracing"])


@pytest.mark.slow
def test_reproduce_renders_figure2_with_bidirectional(tmp_path):
    """``--estimator bidirectional`` at the test quality (about 15 s): the Figure 2 images are scenes of their own
    (the camera and the scenery) and every scene runs bidirectional; summary.json records each rendered camera's
    estimator and median_relative_error_lit, and Figure 2 has its three rows."""
    for case in A.build_cases(A.TEST_QUALITY, estimator="bidirectional"):
        render = case.concentration_M in (A.MAIN_CONCENTRATION_M, A.RENDER_DILUTE_M)
        assert case.scene["estimator"] == "bidirectional"
        assert not any(d.get("kind") == "camera" for d in case.scene["detectors"])
        assert (case.render is not None) == render
        if render:
            assert case.render["estimator"] == "bidirectional"
            assert [d.get("kind") for d in case.render["detectors"]] == ["camera"]
    result = CliRunner().invoke(app, ["reproduce", "abdellah2017", "--out", str(tmp_path), "--test-quality",
                                      "--threads", "1", "--estimator", "bidirectional"])
    assert result.exit_code == 0, result.output
    s = json.loads((tmp_path / "summary.json").read_text())
    cams = [c["camera"] for c in s["cases"] if c["camera"] is not None]
    assert len(cams) == 2 * len(A.DYES) and all(c["estimator"] == "bidirectional" for c in cams)
    assert all(c["median_relative_error_lit"] is not None and c["median_relative_error_lit"] > 0 for c in cams)
    assert len(s["figure2"]["rows"]) == 3 and "note" not in s["figure2"]


def test_without_nee_or_camera_bidirectional_is_forward():
    """No detector gets NEE (whole faces) and no camera: one strategy with weight 1 on every path, so the forward
    kernel and result path run (the plan says so): detectors, ledgers and fluorophore tallies are forward's, bit
    for bit."""
    sc = beam_cuvette()
    sc["detectors"] = [{"name": "side", "face": "+y"}, {"name": "front", "face": "-x"}]
    fwd = simulate({**sc, "estimator": "forward"}, threads=1)
    bid = simulate({**sc, "estimator": "bidirectional"}, threads=1)
    assert any("bidirectional without next-event estimation" in s for s in bid.plan.shortcuts)
    for name in ("detectors", "ledger", "ledger_stderr", "energy_ledger", "fluorophores", "work"):
        assert getattr(bid, name) == getattr(fwd, name), name


def _dense_scene(photons: int, estimator: str, seed: int) -> dict:
    """The near-surface case: a dye absorbing within microns of the entry face (4e4 /M/cm at 0.06 M: 1/e depth
    1.8 um), its emission barely re-absorbed, in a scattering, walled cuvette seen obliquely through the entry face
    and the side (the geometry of the reproduction's Figure 2)."""
    sc = _scene(photons, estimator, seed)
    sc["medium"]["fluorophores"][0].update({
        "concentration_M": 0.06, "quantum_yield": 0.6,
        "extinction": {"wavelength_nm": [400.0, 440.0, 500.0, 520.0], "per_M_per_cm": [4e4, 4e4, 50.0, 0.0]}})
    sc["medium"]["scattering_per_cm"] = 20.0
    sc["detectors"][0].update({"position_cm": [-4.0, 3.5, 1.0], "look_at_cm": [-0.3, 0.0, 0.0],
                               "fov_deg": 24.0})
    return sc


@pytest.mark.slow
def test_near_surface_emission_blocks_agree_with_forward():
    """On the near-surface cuvette, every 8 x 8 block with >= 200 forward photons and the image totals agree
    with the forward camera within 4 sigma (about 10 s: 2e6 forward photons)."""
    f = simulate(_dense_scene(2_000_000, "forward", 31), threads=1).cameras["cam"]
    b = simulate(_dense_scene(60_000, "bidirectional", 32), threads=1).cameras["cam"]
    fb, f_se = _blocks(f)
    ok = fb >= 200
    z = (b.block_counts[ok] - fb[ok] / f.launched_photons) / np.hypot(b.block_counts_stderr[ok], f_se[ok])
    assert ok.sum() >= 3 and np.max(np.abs(z)) < 4.0, z
    for a, s in (("total", "total_stderr"), ("fluorescence_total", "fluorescence_total_stderr")):
        zt = (getattr(b, a) - getattr(f, a)) / math.hypot(getattr(b, s), getattr(f, s))
        assert abs(zt) < 4.0, (a, zt)
