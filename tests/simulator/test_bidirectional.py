"""The bidirectional estimator for face detectors (``estimator: "bidirectional"``, simulator/kernels/bidirectional.py).

References: the forward density of the refracted connection is checked against an independent numpy simulation
of the same event (isotropic or Henyey-Greenstein directions from a vertex, Snell's law and the unpolarized Fresnel
formulas written out here, Beer-Lambert attenuation, the detector's aperture and cone); the estimator is checked
against the forward estimator (validated in tests/simulator/test_fluorescence.py and the MCML/adding-doubling
tests), which shares none of its NEE or MIS code: on two walled cuvettes (clear, scattering) with a small aperture
and a 15 or 20 degree cone, and a whole face.
"""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from simulator import simulate
from simulator.api import load_scene
from simulator.cli import app
from simulator.estimators.bidirectional import nee_geometry, run_bidirectional, strategy_shares
from simulator.kernels.bidirectional import detector_connection, mis_weight, nee_region, roulette_survival
from simulator.lower import lower_scene
from simulator.planner import aperture_area_cm2
from simulator.samples import beam_cuvette

N_MEDIUM, N_WALL = 1.33, 1.5


def _cuvette(scattering: float, photons: int, estimator: str, seed: int) -> dict:
    """beam_cuvette's walled cuvette (1 x 1 x 1.5 cm, 1.25 mm glass, dye absorbing at 440-460 nm) with a pencil
    line at 450 nm, one fluorescence event, and three +y detectors: a 0.3 cm aperture with a 20 degree cone, a
    0.2 cm aperture with a 15 degree cone off centre, the whole face; and the whole through face."""
    sc = beam_cuvette()
    sc["medium"]["scattering_per_cm"] = scattering
    sc["source"] = {"kind": "pencil", "wavelength_nm": 450.0}
    sc["detectors"] = [
        {"name": "side20", "face": "+y", "aperture_radius_cm": 0.3, "acceptance_half_angle_deg": 20.0},
        {"name": "side15", "face": "+y", "aperture_radius_cm": 0.2, "acceptance_half_angle_deg": 15.0,
         "centre_cm": [0.2, 0.3]},
        {"name": "side_face", "face": "+y"},
        {"name": "through", "face": "+x"},
    ]
    sc.update(photons=photons, chunk_photons=5000, seed=seed, estimator=estimator, max_fluorescence_events=1)
    return sc


# ------------------------------------------------------------------ the connection, on fixed geometry
def _fresnel_t(n1: float, n2: float, cos_i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unpolarized Fresnel transmittance and the refracted cosine (0 beyond the critical angle), written out."""
    sin_t2 = (n1 / n2) ** 2 * (1.0 - cos_i ** 2)
    ok = sin_t2 < 1.0
    cos_t = np.sqrt(np.where(ok, 1.0 - sin_t2, 0.0))
    rs = ((n1 * cos_i - n2 * cos_t) / (n1 * cos_i + n2 * cos_t)) ** 2
    rp = ((n1 * cos_t - n2 * cos_i) / (n1 * cos_t + n2 * cos_i)) ** 2
    return np.where(ok, 1.0 - 0.5 * (rs + rp), 0.0), cos_t


def _reference_escape(ki, k: int, x: np.ndarray, d_in: np.ndarray | None, g: float, mu_t: float, n: int,
                      rng: np.random.Generator) -> tuple[float, float, np.ndarray]:
    """Probability (and its standard error) that light leaving ``x`` (isotropically, or HG about ``d_in``) reaches
    detector ``k`` on the +y face without an interaction, by direct simulation; and the exit points reached."""
    if d_in is None:
        mu = rng.uniform(-1.0, 1.0, n)
        phi = rng.uniform(0.0, 2.0 * math.pi, n)
        s = np.sqrt(1.0 - mu * mu)
        d = np.stack([s * np.cos(phi), s * np.sin(phi), mu], axis=1)
    else:
        u = rng.uniform(0.0, 1.0, n)
        # HG inverse CDF (Henyey & Greenstein 1941; e.g. Prahl 1989, eq. 3.28)
        cos_t = (1 + g * g - ((1 - g * g) / (1 - g + 2 * g * u)) ** 2) / (2 * g)
        phi = rng.uniform(0.0, 2.0 * math.pi, n)
        sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t ** 2))
        w = d_in / np.linalg.norm(d_in)
        a = np.array([1.0, 0.0, 0.0]) if abs(w[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = np.cross(w, a)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(w, e1)
        d = (cos_t[:, None] * w + (sin_t * np.cos(phi))[:, None] * e1 + (sin_t * np.sin(phi))[:, None] * e2)
    y_in, y_out = float(ki.inner_hi[1]), float(ki.outer_hi[1])
    up = d[:, 1] > 0
    t = np.where(up, (y_in - x[1]) / np.where(up, d[:, 1], 1.0), np.inf)
    hit = x + t[:, None] * d
    # it must leave the medium through the +y face: the inner plane hit inside the inner face
    ok = up & (np.abs(hit[:, 0]) <= ki.inner_hi[0]) & (np.abs(hit[:, 2]) <= ki.inner_hi[2])
    cos_m = np.where(ok, d[:, 1], 1.0)
    t1, cos_g = _fresnel_t(N_MEDIUM, N_WALL, cos_m)
    t2, cos_a = _fresnel_t(N_WALL, 1.0, cos_g)
    # transverse unit direction and the lateral shift through the glass (Snell: sin_g = n_m sin_m / n_g)
    lat = d[:, [0, 2]]
    sin_m = np.linalg.norm(lat, axis=1)
    e = lat / np.where(sin_m > 0, sin_m, 1.0)[:, None]
    sin_g = N_MEDIUM * sin_m / N_WALL
    shift = (y_out - y_in) * sin_g / np.where(cos_g > 0, cos_g, 1.0)
    exit_xz = hit[:, [0, 2]] + shift[:, None] * e
    centre = ki.det_centre[k][[0, 2]]
    inside = np.sum((exit_xz - centre) ** 2, axis=1) <= ki.det_r2[k]
    in_cone = cos_a >= ki.det_cos_min[k]
    got = ok & (cos_g > 0) & (cos_a > 0) & inside & in_cone
    val = np.where(got, t1 * t2 * np.exp(-mu_t * np.where(ok, t, 0.0)), 0.0)
    return float(val.mean()), float(val.std() / math.sqrt(n)), exit_xz[got]


@pytest.fixture(scope="module")
def geometry():
    scene = load_scene(_cuvette(0.0, 10, "bidirectional", 1))
    ki = lower_scene(scene)
    return scene, ki, nee_geometry(scene, ki, [True, True, True, True])


@pytest.mark.parametrize(("k", "x", "d_in", "g"), [
    (0, (0.1, 0.2, -0.1), None, 0.0),
    (1, (0.25, 0.35, 0.2), None, 0.0),
    (0, (-0.2, 0.4, 0.05), (0.3, 0.8, 0.1), 0.6),
])
def test_connection_density_against_direct_simulation(geometry, k, x, d_in, g):
    """The integral of the connection's forward density f(x -> y) over the aperture (Monte Carlo over the disk)
    equals the probability, by direct simulation of 400 000 directions, of leaving x into the aperture and the cone
    without an interaction (within 4 sigma of both): f is the forward strategy's density in area measure, the one
    MIS compares with NEE's. Every exit point the simulation found lies in NEE's sampling region (nee_region), so
    NEE can make every path forward can."""
    scene, ki, geo = geometry
    xa = np.asarray(x, dtype=float)
    din = np.zeros(3) if d_in is None else np.asarray(d_in, dtype=float) / np.linalg.norm(d_in)
    mu_t = 0.8
    hbuf, nbuf, y = np.empty(3), np.empty(3), np.empty(3)

    # the integral by Monte Carlo over the aperture disk (f is discontinuous at the cone's edge, which cuts the
    # disk, so a product quadrature converges slowly): 50 000 uniform points
    rng = np.random.default_rng(3)
    r = math.sqrt(ki.det_r2[k]) * np.sqrt(rng.uniform(0.0, 1.0, 50_000))
    phi = rng.uniform(0.0, 2 * math.pi, r.size)
    vals = np.empty(r.size)
    for i in range(r.size):
        y[:] = (ki.det_centre[k, 0] + r[i] * math.cos(phi[i]), ki.outer_hi[1],
                ki.det_centre[k, 2] + r[i] * math.sin(phi[i]))
        vals[i] = detector_connection(geo, k, xa, din, g, d_in is None, mu_t, y, hbuf, nbuf)
    area = math.pi * ki.det_r2[k]
    integral, integral_se = area * vals.mean(), area * vals.std() / math.sqrt(vals.size)
    ref, ref_se, exits = _reference_escape(ki, k, xa, None if d_in is None else din, g, mu_t, 400_000,
                                           np.random.default_rng(7))
    assert ref > 0 and exits.shape[0] > 100
    assert abs(integral - ref) < 4 * math.hypot(ref_se, integral_se), (integral, integral_se, ref, ref_se)
    box = np.empty(4)
    assert nee_region(geo, k, xa, box) > 0
    # box: the face's first transverse axis (z for the y axis), then its second (x)
    assert np.all((exits[:, 1] >= box[0]) & (exits[:, 1] <= box[1]) & (exits[:, 0] >= box[2])
                  & (exits[:, 0] <= box[3]))


@pytest.mark.parametrize("beta", [1.0, 2.0])
def test_mis_weights_sum_to_one_per_path(geometry, beta):
    """For paths x -> y that both strategies make, with both densities on area on the outer plane (f for forward,
    q / |R(x)| for NEE), the two weights sum to 1 (to rounding) -- over a grid of vertices and aperture points,
    with and without the connection roulette -- and a path only one strategy makes gets weight 1 there."""
    scene, ki, geo = geometry
    hbuf, nbuf, y, box = np.empty(3), np.empty(3), np.empty(3), np.empty(4)
    d_in = np.array([0.0, 1.0, 0.0])
    sums = []
    for k in (0, 1, 2):
        for x in ((0.0, 0.0, 0.0), (0.3, 0.45, 0.1), (-0.4, -0.3, 0.6), (0.1, 0.49, -0.2)):
            xa = np.asarray(x)
            for mu_t in (0.5, 40.0):
                area = nee_region(geo, k, xa, box)
                q = roulette_survival(mu_t, float(ki.inner_hi[1] - xa[1]), 0.05)
                for u1 in (0.1, 0.5, 0.9):
                    for u2 in (0.2, 0.7):
                        y[:] = (box[2] + u2 * (box[3] - box[2]), ki.outer_hi[1], box[0] + u1 * (box[1] - box[0]))
                        f = detector_connection(geo, k, xa, d_in, 0.5, False, mu_t, y, hbuf, nbuf)
                        if f <= 0.0 or area <= 0.0:
                            continue
                        p_nee = q / area
                        sums.append(mis_weight(p_nee, f, beta) + mis_weight(f, p_nee, beta))
    assert len(sums) > 50
    np.testing.assert_allclose(sums, 1.0, rtol=1e-14)
    assert mis_weight(0.3, 0.0, beta) == 1.0 and mis_weight(0.0, 0.3, beta) == 0.0


def test_aperture_area_against_grid(geometry):
    """The closed-form area of an aperture cut to its face against counting a fine grid: a disk inside the face,
    and one overhanging a corner (a quarter disk: pi r^2 / 4)."""
    scene, ki, _ = geometry
    assert aperture_area_cm2(scene, ki, 0) == pytest.approx(math.pi * 0.09, rel=1e-12)
    corner = lower_scene(load_scene(dict(_cuvette(0.0, 10, "bidirectional", 1), detectors=[
        {"name": "c", "face": "+y", "aperture_radius_cm": 0.5, "centre_cm": [0.625, 0.875]}])))
    assert aperture_area_cm2(None, corner, 0) == pytest.approx(math.pi * 0.25 / 4, rel=1e-12)


# ------------------------------------------------------------------ the estimator against forward
def _bands(det, step_nm: float, width_nm: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    per = np.asarray(det.fluorescence_photons_per_nm) * step_nm
    se = np.asarray(det.fluorescence_photons_per_nm_stderr) * step_nm
    k = int(round(width_nm / step_nm))
    m = per.size // k * k
    return per[:m].reshape(-1, k).sum(axis=1), np.sqrt((se[:m] ** 2).reshape(-1, k).sum(axis=1))


def _agree(fwd, bid, step_nm: float) -> list[float]:
    """z of the band totals and of each 10 nm band with >= 1% of the fluorescence, per detector (asserted < 4)."""
    zs = []
    for name, f in fwd.detectors.items():
        b = bid.detectors[name]
        se = math.hypot(f.fluorescence_total_stderr, b.fluorescence_total_stderr)
        z = (b.fluorescence_total - f.fluorescence_total) / se
        assert abs(z) < 4, (name, f.fluorescence_total, b.fluorescence_total, se)
        zs.append(z)
        fb, fs = _bands(f, step_nm)
        bb, bs = _bands(b, step_nm)
        keep = fb >= 0.01 * fb.sum()
        zb = (bb - fb)[keep] / np.hypot(fs, bs)[keep]
        assert np.all(np.abs(zb) < 4), (name, zb)
    return zs


@pytest.mark.parametrize(("scattering", "fwd_photons", "bid_photons"), [(0.0, 300_000, 30_000),
                                                                          (5.0, 200_000, 30_000)])
def test_bidirectional_agrees_with_forward(scattering, fwd_photons, bid_photons):
    """Band totals and 10 nm bands of the detected fluorescence on every detector (NEE on for the two small
    cones by the étendue policy, off for the two whole faces) within 4 sigma of the forward estimator's; and
    the small cones' errors per photon at least 3x below forward's."""
    fwd = simulate(_cuvette(scattering, fwd_photons, "forward", 11), threads=1)
    bid = simulate(_cuvette(scattering, bid_photons, "bidirectional", 12), threads=1)
    _agree(fwd, bid, 2.0)
    nee = {it.effect.split("'")[1]: it.modelled for it in bid.plan.items if it.effect.startswith("next-event")}
    assert nee == {"side20": True, "side15": True, "side_face": False, "through": False}
    for name in ("side20", "side15"):
        f, b = fwd.detectors[name], bid.detectors[name]
        per_f = f.fluorescence_total_stderr / f.fluorescence_total * math.sqrt(fwd_photons)
        per_b = b.fluorescence_total_stderr / b.fluorescence_total * math.sqrt(bid_photons)
        assert per_b < per_f / 3, (name, per_f, per_b)


def test_nee_to_a_whole_face_agrees_with_forward():
    """NEE forced on for the whole +y face and the through face (the policy leaves them off) on the scattering
    cuvette: every detector within 4 sigma of forward; NEE carries most of each estimate, the forward-only paths
    the rest of the whole faces'."""
    scene = load_scene(_cuvette(5.0, 20_000, "bidirectional", 13))
    ki = lower_scene(scene)
    tally = run_bidirectional(scene, ki, photons=20_000, seed=13, chunk_photons=5000, nee=[True] * 4)
    m, se, tot, tot_se = tally.estimates(True)
    fwd = simulate(_cuvette(5.0, 200_000, "forward", 14), threads=1)
    for k, name in enumerate(("side20", "side15", "side_face", "through")):
        f = fwd.detectors[name]
        z = (tot[k] - f.fluorescence_total) / math.hypot(tot_se[k], f.fluorescence_total_stderr)
        assert abs(z) < 4, (name, tot[k], f.fluorescence_total)
    shares = strategy_shares(tally)
    assert np.all(shares[:, 0] > 0.5), shares
    # the paths NEE cannot make (a reflection after the last vertex; the beam straight through) are counted
    # forward with weight 1, and carry a part of the whole faces' light
    assert shares[2, 2] > 0.01 and shares[3, 2] > 0.01, shares


def test_bidirectional_does_not_depend_on_batches_or_threads():
    scene = load_scene(_cuvette(5.0, 4000, "bidirectional", 5))
    ki = lower_scene(scene)
    tallies = [run_bidirectional(scene, ki, photons=4000, seed=5, chunk_photons=500, threads=t, batch_chunks=b)
               for t, b in ((1, 1), (2, 4), (1, 3))]
    for t in tallies[1:]:
        assert np.array_equal(t.det_w, tallies[0].det_w) and np.array_equal(t.tot_sq, tallies[0].tot_sq)
        assert np.array_equal(t.fates, tallies[0].fates)


@pytest.mark.slow
def test_bidirectional_agrees_with_forward_large():
    """The scattering cuvette with a dense, strongly scattering medium (mu_s 30 cm^-1, g 0.6), a 10 degree cone
    and 2e6 forward photons: every detector within 4 sigma."""
    fwd_sc = _cuvette(30.0, 2_000_000, "forward", 21)
    bid_sc = _cuvette(30.0, 200_000, "bidirectional", 22)
    for sc in (fwd_sc, bid_sc):
        sc["detectors"][1]["acceptance_half_angle_deg"] = 10.0
    _agree(simulate(fwd_sc), simulate(bid_sc), 2.0)


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize(("change", "expected"), [
    ({"geometry": {"kind": "slab", "thickness_cm": 1.0, "n_medium": 1.33}, "detectors": [
        {"kind": "camera", "name": "cam", "position_cm": [0, 0, 5], "look_at_cm": [0, 0, 0], "fov_deg": 30,
         "pixels": [8, 8]}]}, "geometry kind 'slab'"),
    ({"detectors": [{"name": "side", "face": "+y", "view": {"window_cm": [0.2, 0.2]}}]}, "detectors.0.view"),
    ({"detectors": [{"name": "side", "face": "+y", "time_gate_ns": {"start": 0, "stop": 2, "step": 0.1}}]},
     "detectors.0.time_gate_ns"),
    ({"medium": {"solvent": "water", "raman": True, "scattering_per_cm": 1.0}, "geometry": {
        "kind": "cuvette", "inner_size_cm": [1, 1, 1], "wall_thickness_cm": 0.1, "n_wall": 1.5}}, "medium.raman"),
    ({"detectors": []}, "at least one detector"),
])
def test_bad_bidirectional_scene_exits_2(tmp_path, change, expected):
    scene = copy.deepcopy(_cuvette(1.0, 100, "bidirectional", 1))
    scene.update(change)
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    result = CliRunner().invoke(app, ["simulate", str(path)])
    assert result.exit_code == 2, result.output
    assert expected in result.output and "Traceback" not in result.output
