"""The camera detector: validation, determinism, and its image against independent references.

* Analytic: in an index-matched clear cube (n = 1 inside and out, no walls) a pencil beam excites a dye whose
  emission it does not absorb; each emitted photon flies straight out, so the fraction that crosses a lens disk of
  radius a at distance D on the +y axis is QY * integral p(x) Omega(x) / (4 pi) dx along the beam (p the
  Beer-Lambert absorption density, Omega the disk's solid angle by quadrature). The camera's image-summed count
  must match within 4 sigma.
* Independent image: the same case traced by a few lines of numpy (emission point on the beam, isotropic
  direction, straight exit through the cube's face, lens crossing, pinhole projection), binned into the image's
  columns and rows; the two histograms must agree (two-sample chi-square).
* Silhouette: in a scattering cuvette with glass walls seen obliquely, no count falls more than one pixel outside
  the projection of the cuvette's outer box.
"""

from __future__ import annotations

import copy
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.path import Path as MplPath
from scipy.spatial import ConvexHull
from typer.testing import CliRunner

from simulator import simulate
from simulator.api import scene_sha256
from simulator.camera import (
    cmf_band_integrals,
    exposure_factor,
    pixel_etendue_cm2_sr,
    write_png,
    xyz_to_srgb,
)
from simulator.cli import app
from simulator.scene import MAX_CAMERA_CELLS, Scene

HALF = 0.5
A_450 = 1.0  # decadic absorbance of the 1 cm path at 450 nm
QY = 1.0
D_CM = 5.0  # lens distance from the cube's centre
LENS_CM = 1.0
N_PHOTONS = 400_000


def _clear_cube() -> dict:
    return {
        "geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.0], "wall_thickness_cm": 0.0,
                     "n_medium": 1.0, "n_outside": 1.0},
        "medium": {"fluorophores": [{
            "name": "dye", "concentration_M": A_450 / 1e4, "quantum_yield": QY,
            # absorbs 400-480 nm only; emits 520-600 nm, where nothing absorbs
            "extinction": {"wavelength_nm": [400.0, 480.0, 490.0], "per_M_per_cm": [1e4, 1e4, 0.0]},
            "emission": {"wavelength_nm": [520.0, 560.0, 600.0], "relative": [0.0, 1.0, 0.0]},
        }]},
        "source": {"kind": "pencil", "wavelength_nm": 450.0},
        "detectors": [
            {"name": "side", "face": "+y"},
            {"kind": "camera", "name": "cam", "position_cm": [0.0, D_CM, 0.0], "look_at_cm": [0.0, 0.0, 0.0],
             "fov_deg": 30.0, "pixels": [32, 24], "lens_radius_cm": LENS_CM, "band_nm": 20.0},
        ],
        "spectral_grid": {"start_nm": 400.0, "stop_nm": 700.0, "step_nm": 5.0},
        "photons": N_PHOTONS,
        "seed": 11,
    }


def _disk_solid_angle(a: float, h: float, rho: float, n: int = 96) -> float:
    """Solid angle of a disk of radius ``a`` seen from a point at axial distance ``h``, lateral offset ``rho``."""
    r, wr = np.polynomial.legendre.leggauss(n)
    r = 0.5 * a * (r + 1.0)
    wr = 0.5 * a * wr
    phi, wp = np.polynomial.legendre.leggauss(n)
    phi = math.pi * (phi + 1.0)
    wp = math.pi * wp
    rr, pp = np.meshgrid(r, phi, indexing="ij")
    dist2 = h * h + rr * rr + rho * rho - 2.0 * rr * rho * np.cos(pp)
    return float(np.sum(np.outer(wr, wp) * h * rr / dist2**1.5))


@pytest.fixture(scope="module")
def clear():
    return simulate(_clear_cube(), threads=1)


def test_lens_fraction_matches_solid_angle(clear):
    mu = A_450 * math.log(10.0)
    xs, wx = np.polynomial.legendre.leggauss(64)
    xs = HALF * xs
    wx = HALF * wx
    density = mu * np.exp(-mu * (xs + HALF))  # absorption per cm along the beam, per launched photon
    omega = np.array([_disk_solid_angle(LENS_CM, D_CM, abs(x)) for x in xs])
    expected = QY * float(np.sum(wx * density * omega / (4.0 * math.pi)))
    cam = clear.cameras["cam"]
    assert cam.counts.sum() == round(cam.total * N_PHOTONS) > 1000
    # nothing elastic can reach the lens: the beam leaves through +x, along x
    assert np.array_equal(cam.counts, cam.fluorescence_counts)
    assert abs(cam.fluorescence_total - expected) < 4.0 * cam.fluorescence_total_stderr, (
        cam.fluorescence_total, expected, cam.fluorescence_total_stderr)
    # band-wise: all counts in the 520-600 nm bands, summing to the total
    edges = np.asarray(cam.band_edges_nm)
    per_band = cam.counts.sum(axis=(0, 1))
    assert per_band[(edges[1:] <= 520.0) | (edges[:-1] >= 600.0)].sum() == 0
    assert np.isclose(np.sum(np.asarray(cam.fluorescence_photons_per_nm) * np.diff(edges)), cam.fluorescence_total)


def _naive_image(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Column and row histograms of the clear cube's lens hits, traced independently in numpy."""
    rng = np.random.default_rng(seed)
    mu = A_450 * math.log(10.0)
    absorbed = -np.expm1(-2.0 * HALF * mu)
    x0 = -HALF - np.log1p(-rng.random(n) * absorbed) / mu  # Beer-Lambert absorption point on the beam
    cos_t = 2.0 * rng.random(n) - 1.0
    phi = 2.0 * math.pi * rng.random(n)
    sin_t = np.sqrt(1.0 - cos_t**2)
    d = np.stack([sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t], axis=1)
    p = np.stack([x0, np.zeros(n), np.zeros(n)], axis=1)
    # exit through the cube's surface: the nearest of the planes ahead
    with np.errstate(divide="ignore"):
        t = np.where(d > 0, (HALF - p) / d, np.where(d < 0, (-HALF - p) / d, np.inf)).min(axis=1)
    e = p + t[:, None] * d
    # lens plane y = D (the camera looks along -y); hit point within the lens radius
    ahead = d[:, 1] > 0
    s = (D_CM - e[:, 1]) / np.where(ahead, d[:, 1], 1.0)
    hx = e[:, 0] + s * d[:, 0]
    hz = e[:, 2] + s * d[:, 2]
    hit = ahead & (hx**2 + hz**2 <= LENS_CM**2)
    e = e[hit]
    # pinhole at the lens centre: image right is -x, image up is +z, at depth D - y
    depth = D_CM - e[:, 1]
    tan_x = math.tan(math.radians(15.0))
    tan_y = tan_x * 24 / 32
    u = -e[:, 0] / depth / tan_x
    v = e[:, 2] / depth / tan_y
    col = np.floor((u + 1.0) / 2.0 * 32).astype(int)
    row = np.floor((1.0 - v) / 2.0 * 24).astype(int)
    return np.bincount(col, minlength=32), np.bincount(row, minlength=24)


def _two_sample_chi2(a: np.ndarray, b: np.ndarray) -> tuple[float, int]:
    """Chi-square of two histograms of different totals (bins empty in both dropped), and its degrees of freedom."""
    keep = (a + b) > 0
    a, b = a[keep].astype(float), b[keep].astype(float)
    ka, kb = math.sqrt(b.sum() / a.sum()), math.sqrt(a.sum() / b.sum())
    chi2 = float(np.sum((ka * a - kb * b) ** 2 / (a + b)))
    return chi2, int(keep.sum()) - 1


def test_image_matches_independent_trace(clear):
    from scipy.stats import chi2 as chi2_dist

    cam = clear.cameras["cam"]
    cols_naive, rows_naive = _naive_image(2_000_000, seed=5)
    cols = cam.counts.sum(axis=(0, 2))
    rows = cam.counts.sum(axis=(1, 2))
    # the exit points spread along the beam's image (columns) and, narrowly, across it (rows: a lens of radius
    # 1 cm at 5 cm sees the beam through a band |z| <~ 0.1 cm of the +y face)
    for ours, theirs, min_dof in ((cols, cols_naive, 10), (rows, rows_naive, 3)):
        chi2, dof = _two_sample_chi2(ours, theirs)
        assert dof >= min_dof
        assert chi2_dist.sf(chi2, dof) > 1e-4, (chi2, dof, ours, theirs)
    # the emission is brightest near the entry face (x = -0.5), which the camera sees on its right
    assert cols[16:].sum() > 1.5 * cols[:16].sum()


def _oblique_scene(photons: int = 60_000) -> dict:
    return {
        "geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 2.0], "wall_thickness_cm": 0.1,
                     "n_wall": 1.5, "n_medium": 1.33},
        "medium": {"scattering_per_cm": 20.0, "anisotropy": 0.7, "absorption_per_cm": 0.05, "fluorophores": [{
            "name": "dye", "concentration_M": 2e-5, "quantum_yield": 0.8,
            "extinction": {"wavelength_nm": [400.0, 450.0, 500.0, 520.0], "per_M_per_cm": [1e4, 2e4, 1e4, 0.0]},
            "emission": {"wavelength_nm": [500.0, 550.0, 600.0], "relative": [0.0, 1.0, 0.0]},
        }]},
        "source": {"kind": "beam", "radius_cm": 0.2, "wavelength_nm": 450.0},
        "detectors": [
            {"name": "side", "face": "+y", "aperture_radius_cm": 0.3},
            {"kind": "camera", "name": "cam", "position_cm": [3.0, 6.0, 2.5], "look_at_cm": [0.0, 0.0, 0.0],
             "fov_deg": 25.0, "pixels": [40, 30], "lens_radius_cm": 1.5},
        ],
        "spectral_grid": {"start_nm": 400.0, "stop_nm": 650.0, "step_nm": 5.0},
        "photons": photons,
        "chunk_photons": 2048,
        "seed": 4,
    }


TWO_THREADS_SCRIPT = """
import json, sys
import numpy as np
from simulator import simulate
r = simulate(json.loads(sys.argv[1]), threads=2)
c = r.cameras["cam"]
np.savez(sys.argv[2], counts=c.counts, fluorescence_counts=c.fluorescence_counts, xyz=c.xyz)
print(c.model_dump_json())
"""


@pytest.fixture(scope="module")
def oblique(tmp_path_factory):
    """The oblique scene at 1 thread (in this process) and at 2 threads (a subprocess with NUMBA_NUM_THREADS=2,
    so the comparison holds even when the test run itself is limited to one numba thread)."""
    one = simulate(_oblique_scene(), threads=1)
    out = tmp_path_factory.mktemp("two") / "two.npz"
    root = str(Path(__file__).resolve().parents[2])
    env = {**os.environ, "NUMBA_NUM_THREADS": "2",
           "PYTHONPATH": os.pathsep.join([root, *filter(None, [os.environ.get("PYTHONPATH")])])}
    proc = subprocess.run([sys.executable, "-c", TWO_THREADS_SCRIPT, json.dumps(_oblique_scene()), str(out)],
                          env=env, cwd=root, capture_output=True, text=True, timeout=600, check=True)
    return one, np.load(out), json.loads(proc.stdout.strip().splitlines()[-1])


def test_image_identical_at_one_and_two_threads(oblique):
    one, two, two_summary = oblique
    a = one.cameras["cam"]
    assert a.counts.sum() > 200 and a.fluorescence_counts.sum() > 50
    assert np.array_equal(a.counts, two["counts"])
    assert np.array_equal(a.fluorescence_counts, two["fluorescence_counts"])
    assert np.array_equal(a.xyz, two["xyz"])
    assert json.loads(a.model_dump_json()) == two_summary


def test_image_does_not_depend_on_the_batch_size():
    from simulator.estimators.forward import run_forward
    from simulator.lower import lower_scene

    scene = Scene.model_validate(_oblique_scene(photons=12_000))
    ki = lower_scene(scene)
    images = [run_forward(ki, photons=scene.photons, seed=scene.seed, chunk_photons=scene.chunk_photons,
                          batch_chunks=b).cam_image for b in (1, 4)]
    assert images[0].sum() > 20 and np.array_equal(images[0], images[1])


def _silhouette_distance_px(scene: Scene, cam_index: int) -> np.ndarray:
    """(height, width) distance in pixels from each pixel centre to the projected outer box (0 inside it)."""
    cam = scene.cameras[cam_index]
    lo, hi = scene.outer_box_cm()
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    axis, right, up = cam.frame()
    q = corners - np.asarray(cam.position_cm)
    depth = q @ axis
    assert np.all(depth > 0)
    tx, ty = cam.tan_half_fov()
    w, h = cam.pixels
    px = ((q @ right) / depth / tx + 1.0) / 2.0 * w  # pixel units, column
    py = (1.0 - (q @ up) / depth / ty) / 2.0 * h  # row
    pts = np.stack([px, py], axis=1)
    hull = pts[ConvexHull(pts).vertices]
    cx, cy = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    centres = np.stack([cx.ravel(), cy.ravel()], axis=1)
    inside = MplPath(hull).contains_points(centres)
    dist = np.full(centres.shape[0], np.inf)
    for a, b in zip(hull, np.roll(hull, -1, axis=0), strict=True):
        ab = b - a
        t = np.clip(((centres - a) @ ab) / (ab @ ab), 0.0, 1.0)
        dist = np.minimum(dist, np.linalg.norm(centres - (a + t[:, None] * ab), axis=1))
    return np.where(inside, 0.0, dist).reshape(h, w)


def test_counts_only_inside_the_silhouette(oblique):
    result = oblique[0]
    cam = result.cameras["cam"]
    dist = _silhouette_distance_px(Scene.model_validate(_oblique_scene()), 0)
    outside = dist > 1.0
    assert outside.mean() > 0.3 and (dist == 0).mean() > 0.1  # the frame shows the cuvette and space around it
    assert cam.counts.sum(axis=2)[outside].sum() == 0
    assert cam.fluorescence_counts.sum(axis=2)[dist == 0].sum() == cam.fluorescence_counts.sum()


def test_camera_energy_check_and_json(oblique):
    result = oblique[0]
    names = [c.name for c in result.checks.energy]
    assert "camera 'cam': detected energy <= emitted energy" in names
    dumped = json.loads(result.model_dump_json())
    cam = dumped["cameras"]["cam"]
    assert "counts" not in cam and "xyz" not in cam  # the arrays stay out of the JSON
    assert len(cam["photons_per_nm"]) == len(cam["band_edges_nm"]) - 1
    assert 0 < cam["energy_fraction"] < 1


# ---------------------------------------------------------------------------------------------- the scene model
def test_scenes_without_kind_are_face_detectors_and_hashes_do_not_change():
    base = _oblique_scene()
    base["detectors"] = base["detectors"][:1]
    explicit = copy.deepcopy(base)
    explicit["detectors"][0]["kind"] = "face"
    a, b = Scene.model_validate(base), Scene.model_validate(explicit)
    assert a == b and scene_sha256(a) == scene_sha256(b)
    assert "kind" not in a.model_dump()["detectors"][0]


def test_camera_scene_round_trips():
    scene = Scene.model_validate(_oblique_scene())
    again = Scene.model_validate_json(scene.model_dump_json())
    assert again == scene and scene_sha256(again) == scene_sha256(scene)
    assert [d.name for d in again.face_detectors] == ["side"] and [c.name for c in again.cameras] == ["cam"]


def _cam_scene(**camera) -> str:
    scene = _oblique_scene()
    scene["detectors"][1].update(camera)
    return json.dumps(scene)


BAD_CAMERAS = [
    ("look_at_is_position", {"look_at_cm": [3.0, 6.0, 2.5]}, ["detectors.1", "look_at_cm must differ"]),
    ("fov_zero", {"fov_deg": 0.0}, ["detectors.1.fov_deg"]),
    ("fov_180", {"fov_deg": 180.0}, ["detectors.1.fov_deg"]),
    ("pixels_zero", {"pixels": [0, 10]}, ["detectors.1.pixels.0"]),
    ("pixels_too_many", {"pixels": [10, 2000]}, ["detectors.1.pixels.1", "1024"]),
    ("too_many_cells", {"pixels": [1024, 1024], "band_nm": 5.0}, ["detectors.1", "cells", str(MAX_CAMERA_CELLS)]),
    ("lens_radius_zero", {"lens_radius_cm": 0.0}, ["detectors.1.lens_radius_cm"]),
    ("inside_the_cuvette", {"position_cm": [0.0, 0.2, 0.0]}, ["detectors.1.position_cm", "inside"]),
    ("lens_touches_the_cuvette", {"position_cm": [0.0, 1.0, 0.0], "lens_radius_cm": 1.0},
     ["detectors.1.position_cm", "0.4 cm from"]),
    ("up_along_the_axis", {"up": [-3.0, -6.0, -2.5]}, ["detectors.1", "up must not be parallel"]),
    ("unknown_key", {"focus_cm": 3.0}, ["detectors.1.focus_cm"]),
    ("unknown_kind", {"kind": "pinhole"}, ["detectors.1.kind"]),
]


@pytest.mark.parametrize(("text", "expected"), [pytest.param(_cam_scene(**c), e, id=i) for i, c, e in BAD_CAMERAS])
def test_bad_camera_exits_2_naming_the_field(tmp_path, text, expected):
    path = tmp_path / "scene.json"
    path.write_text(text)
    result = CliRunner().invoke(app, ["simulate", str(path)])
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    for s in expected:
        assert s in result.output, (s, result.output)


def test_chunk_photons_bounded_with_cameras(tmp_path):
    scene = _oblique_scene()
    scene["chunk_photons"] = 5_000_000
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    result = CliRunner().invoke(app, ["simulate", str(path)])
    assert result.exit_code == 2 and "chunk_photons" in result.output


def test_cli_writes_camera_files(tmp_path):
    scene = _oblique_scene(photons=3000)
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    out = tmp_path / "out.json"
    result = CliRunner().invoke(app, ["simulate", str(path), "--output", str(out), "--threads", "1"])
    assert result.exit_code == 0, result.output
    data = np.load(tmp_path / "out.camera-cam.npz")
    assert data["counts"].shape == (30, 40, 26)  # 51 bins of 5 nm in bands of 2 bins
    from PIL import Image

    png = Image.open(tmp_path / "out.camera-cam.png")
    assert png.size == (40, 30) and float(png.text["exposure_factor"]) > 0


# ---------------------------------------------------------------------------------------------- units and colour
def test_pixel_etendue_matches_quadrature():
    from scipy import integrate

    tan = (0.3, 0.2)
    g = pixel_etendue_cm2_sr(tan, (6, 4), 0.5)
    # pixel (row 0, column 5): x in [0.2, 0.3], y in [0.1, 0.2]
    ref = integrate.dblquad(lambda y, x: 1.0 / (1.0 + x * x + y * y) ** 2, 0.2, 0.3, 0.1, 0.2)[0]
    assert math.isclose(g[0, 5], math.pi * 0.25 * ref, rel_tol=1e-9)
    whole = integrate.dblquad(lambda y, x: 1.0 / (1.0 + x * x + y * y) ** 2, -0.3, 0.3, -0.2, 0.2)[0]
    assert math.isclose(g.sum(), math.pi * 0.25 * whole, rel_tol=1e-9)
    assert np.allclose(g, g[::-1, ::-1])  # symmetric about the axis


def test_equal_energy_spectrum_is_white():
    edges = np.arange(360.0, 831.0, 10.0)
    xyz = np.ones(edges.size - 1) @ cmf_band_integrals(edges)
    x, y = xyz[0] / xyz.sum(), xyz[1] / xyz.sum()
    assert abs(x - 1 / 3) < 2e-3 and abs(y - 1 / 3) < 2e-3  # illuminant E
    # a narrow band at 550 nm is green in sRGB
    green = np.zeros(edges.size - 1)
    green[np.searchsorted(edges, 550.0) - 1] = 1.0
    rgb = xyz_to_srgb((green @ cmf_band_integrals(edges))[None, None, :], 1.0)[0, 0]
    assert rgb[1] > rgb[0] and rgb[1] > rgb[2]


def test_exposure_maps_the_99th_percentile_to_one(tmp_path):
    rng = np.random.default_rng(0)
    y = rng.random((50, 40)) * 7.0
    y[:10] = 0.0  # unlit pixels do not count
    xyz = np.stack([y, y, y], axis=2)
    k = exposure_factor([xyz])
    assert math.isclose(k * np.percentile(y[y > 0], 99.0), 1.0)
    assert exposure_factor([np.zeros((3, 3, 3))]) == 1.0
    path = write_png(tmp_path / "x.png", xyz_to_srgb(xyz, k), {"exposure_factor": f"{k:.6g}"})
    from PIL import Image

    assert Image.open(path).text["exposure_factor"] == f"{k:.6g}"
