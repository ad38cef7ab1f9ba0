"""Detectors: apertures and acceptance cones against solid angles, and exact identities of the tally.

Solid-angle tests
-----------------
A clear (non-scattering), index-matched cube cuvette (n = 1 everywhere, no walls, 1 cm) holds a fluorophore that
absorbs only at 400-500 nm and emits only at 550-650 nm (no reabsorption). A pencil beam at 450 nm runs along the
x axis (y = z = 0) from the "-x" face. By Beer-Lambert (Lakowicz, "Principles of Fluorescence Spectroscopy",
section 2.1) the fraction absorbed is 1 - 10^-A and the absorption depth s = x + 1/2 has density
mu exp(-mu s) / (1 - exp(-mu)), mu = ln(10) A. Each absorption emits with probability QY, isotropically, and with
no interface reflecting (index matching) the emitted photon leaves along a straight line. So a detector that accepts
the set D of (exit point, direction) is hit with probability

    P = QY (1 - 10^-A) <Omega_D(x) / (4 pi)>_x,

Omega_D(x) the solid angle of directions from (x, 0, 0) that D accepts. The references below compute Omega_D by
deterministic quadrature (numpy / scipy), independently of the simulator:

* disk aperture of radius a in the plane y = h (from the emission point), centre at lateral offset rho:
  Omega = int_0^a r dr int_0^2pi h / (h^2 + r^2 + rho^2 - 2 r rho cos phi)^(3/2) dphi (the solid angle integral
  dOmega = cos(theta) dA / R^2), by Gauss-Legendre; checked on axis against 2 pi (1 - h / sqrt(h^2 + a^2))
  (e.g. Jackson, "Classical Electrodynamics", 3rd ed., problem 1.? / any table of solid angles);
* rectangle (a whole face): Omega = sum of signed corner terms atan(X Y / (h sqrt(h^2 + X^2 + Y^2))) (the solid
  angle of a rectangle with one corner above the foot point; e.g. R. P. Gardner & K. Verghese, Nucl. Instrum.
  Methods 93:163 (1971)); checked: the six faces of the cube sum to 4 pi;
* acceptance cone of half angle theta_c around +y on the whole +y face: directions at polar angle theta from +y
  and azimuth phi leave the face at lateral position (x + h tan(theta) cos phi, h tan(theta) sin phi), which must
  lie within the face; the allowed phi measure is closed form, theta is integrated with scipy.integrate.quad.

Counts are binomial (one Bernoulli trial per launched photon; the estimator is analog), sd = sqrt(P (1 - P) / N);
assertions are |x - P| < 4 sd + (quadrature error, < 1e-6 here).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from simulator import simulate

A = 1.0  # decadic absorbance along the 1 cm path at 450 nm
QY = 0.8
EPS = 1.0e4
N_PHOTONS = 200_000
HALF = 0.5  # half size of the cube (cm)
FACES = ("-x", "+x", "-y", "+y", "-z", "+z")

DISKS = {  # name: (radius, centre on the +y face)
    "disk_centre": (0.3, (0.0, HALF, 0.0)),
    "disk_offset": (0.25, (0.2, HALF, -0.1)),
}
CONE_DEG = 30.0
NESTED_RADII = (0.1, 0.2, 0.35)
NESTED_ANGLES = (10.0, 25.0, 60.0)


def _scene() -> dict:
    detectors = [{"name": f, "face": f} for f in FACES]
    detectors += [{"name": k, "face": "+y", "aperture_radius_cm": a, "centre_cm": list(c)}
                  for k, (a, c) in DISKS.items()]
    detectors.append({"name": "cone", "face": "+y", "acceptance_half_angle_deg": CONE_DEG})
    detectors += [{"name": f"r{r}", "face": "+z", "aperture_radius_cm": r} for r in NESTED_RADII]
    detectors += [{"name": f"deg{t}", "face": "+z", "acceptance_half_angle_deg": t} for t in NESTED_ANGLES]
    detectors += [{"name": f"r{r}_deg{t}", "face": "+z", "aperture_radius_cm": r, "acceptance_half_angle_deg": t}
                  for r in NESTED_RADII for t in NESTED_ANGLES]
    return {
        "geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.0], "n_medium": 1.0, "n_outside": 1.0},
        "medium": {"fluorophores": [{
            "name": "dye", "concentration_M": A / EPS, "quantum_yield": QY,
            "extinction": {"wavelength_nm": [400.0, 500.0], "per_M_per_cm": [EPS, EPS]},
            "emission": {"wavelength_nm": [550.0, 600.0, 650.0], "relative": [0.0, 1.0, 0.0]},
        }]},
        "source": {"kind": "pencil", "wavelength_nm": 450.0},
        "detectors": detectors,
        "spectral_grid": {"start_nm": 400.0, "stop_nm": 700.0, "step_nm": 5.0},
        "photons": N_PHOTONS,
        "seed": 2024,
    }


@pytest.fixture(scope="module")
def result():
    return simulate(_scene())


# ------------------------------------------------------------------------------ independent references
def _gauss(n, lo, hi):
    t, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (hi - lo) * t + 0.5 * (hi + lo), 0.5 * (hi - lo) * w


def disk_solid_angle(a: float, h: float, rho: float, n: int = 96) -> float:
    """Solid angle of a disk of radius a at normal distance h, its centre at lateral offset rho from the foot."""
    r, wr = _gauss(n, 0.0, a)
    phi, wp = _gauss(2 * n, 0.0, 2 * math.pi)
    rr, pp = np.meshgrid(r, phi, indexing="ij")
    f = h * rr / (h * h + rr * rr + rho * rho - 2 * rr * rho * np.cos(pp)) ** 1.5
    return float(wr @ f @ wp)


def rectangle_solid_angle(h: float, u1: float, u2: float, v1: float, v2: float) -> float:
    """Solid angle of the rectangle [u1, u2] x [v1, v2] (coordinates relative to the foot point) at distance h."""

    def corner(x, y):
        return math.atan(x * y / (h * math.sqrt(h * h + x * x + y * y)))

    return corner(u2, v2) - corner(u1, v2) - corner(u2, v1) + corner(u1, v1)


def cone_on_face_fraction(x: float, theta_c: float, h: float = HALF) -> float:
    """Fraction of isotropic directions from (x, 0, 0) within theta_c of +y that leave through the whole +y face."""

    def allowed_phi(theta):
        rho = h * math.tan(theta)
        if rho == 0.0:
            return 2 * math.pi
        # need |x + rho cos phi| <= HALF (the z offset rho |sin phi| <= h tan(30 deg) < HALF always)
        c1 = max(-1.0, min(1.0, (-HALF - x) / rho))
        c2 = max(-1.0, min(1.0, (HALF - x) / rho))
        return 2.0 * (math.acos(c1) - math.acos(c2))

    kinks = [t for t in (math.atan((HALF - abs(x)) / h),) if 0 < t < theta_c]
    val, _ = quad(lambda t: math.sin(t) * allowed_phi(t), 0.0, theta_c, points=kinks or None, epsabs=1e-12,
                  epsrel=1e-12, limit=200)
    return val / (4 * math.pi)


def beer_lambert_average(f, n: int = 64, splits=()) -> float:
    """<f(x)> over the absorption points x in [-1/2, 1/2] of the beam (density mu e^(-mu (x + 1/2)) / (1 - e^-mu))."""
    mu = math.log(10.0) * A
    edges = [-HALF, *sorted(splits), HALF]
    total = 0.0
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        xs, ws = _gauss(n, lo, hi)
        dens = mu * np.exp(-mu * (xs + HALF)) / (1.0 - math.exp(-mu))
        total += float(sum(w * d * f(x) for x, w, d in zip(xs, ws, dens, strict=True)))
    return total


P_FLUORESCENCE = QY * (1.0 - 10.0 ** (-A))


def _check(got: float, expected: float, n: int = N_PHOTONS, bias: float = 1e-6):
    sd = math.sqrt(expected * (1.0 - expected) / n)
    assert abs(got - expected) < 4 * sd + bias, (
        f"got {got}, expected {expected}, sd {sd}, dev {(got - expected) / sd:.2f}")


def test_references_are_self_consistent():
    # disk on axis: 2 pi (1 - h / sqrt(h^2 + a^2))
    for a, h in ((0.3, 0.5), (1.0, 0.1), (0.05, 2.0)):
        assert disk_solid_angle(a, h, 0.0) == pytest.approx(2 * math.pi * (1 - h / math.hypot(h, a)), rel=1e-12)
    # off axis: converged in the number of nodes
    assert disk_solid_angle(0.25, 0.5, 0.3) == pytest.approx(disk_solid_angle(0.25, 0.5, 0.3, n=192), rel=1e-10)
    # the six faces of the cube seen from an interior point sum to 4 pi
    x = 0.37
    faces = [rectangle_solid_angle(x + HALF, -HALF, HALF, -HALF, HALF),
             rectangle_solid_angle(HALF - x, -HALF, HALF, -HALF, HALF)]
    faces += [rectangle_solid_angle(HALF, -HALF - x, HALF - x, -HALF, HALF)] * 4
    assert sum(faces) == pytest.approx(4 * math.pi, rel=1e-12)
    # a small disk far away: Omega ~ pi a^2 cos^3(theta) / h^2
    h, rho, a = 1.0, 1.0, 1e-3
    assert disk_solid_angle(a, h, rho) == pytest.approx(math.pi * a * a * (h / math.hypot(h, rho)) ** 3 / h**2,
                                                        rel=1e-5)
    # cone without clipping by the face edge: (1 - cos theta_c) / 2
    theta = math.radians(CONE_DEG)
    assert cone_on_face_fraction(0.0, theta) == pytest.approx((1 - math.cos(theta)) / 2, rel=1e-12)
    assert cone_on_face_fraction(0.45, theta) < (1 - math.cos(theta)) / 2


# ------------------------------------------------------------------------------ apertures and cones vs solid angles
@pytest.mark.parametrize("name", sorted(DISKS))
def test_disk_aperture_matches_solid_angle(result, name):
    a, (cx, _, cz) = DISKS[name]
    expected = P_FLUORESCENCE * beer_lambert_average(
        lambda x: disk_solid_angle(a, HALF, math.hypot(x - cx, cz)) / (4 * math.pi))
    d = result.detectors[name]
    _check(d.fluorescence_total, expected)
    # only fluorescence reaches the +y face (nothing scatters the beam)
    assert d.total == d.fluorescence_total


def test_acceptance_cone_matches_solid_angle(result):
    theta = math.radians(CONE_DEG)
    kink = HALF - HALF * math.tan(theta)  # beyond this x part of the cone misses the face
    expected = P_FLUORESCENCE * beer_lambert_average(lambda x: cone_on_face_fraction(x, theta), splits=(kink,))
    _check(result.detectors["cone"].fluorescence_total, expected)


def test_whole_faces_match_solid_angles(result):
    def face_fraction(face):
        def f(x):
            if face == "-x":
                return rectangle_solid_angle(x + HALF, -HALF, HALF, -HALF, HALF) / (4 * math.pi)
            if face == "+x":
                return rectangle_solid_angle(HALF - x, -HALF, HALF, -HALF, HALF) / (4 * math.pi)
            return rectangle_solid_angle(HALF, -HALF - x, HALF - x, -HALF, HALF) / (4 * math.pi)
        return beer_lambert_average(f)

    expected = {f: P_FLUORESCENCE * face_fraction(f) for f in FACES}
    assert sum(expected.values()) == pytest.approx(P_FLUORESCENCE, rel=1e-10)
    for f in FACES:
        _check(result.detectors[f].fluorescence_total, expected[f])
    # the ledger splits escapes by face: entry face "-x" (R_diffuse: the fluorescence entered), opposite "+x"
    # (T_diffuse: fluoresced), the rest escaped_other; the unabsorbed beam is T_unscattered = 10^-A
    _check(result.ledger["R_diffuse"], expected["-x"])
    _check(result.ledger["T_diffuse"], expected["+x"])
    _check(result.ledger["escaped_other"], sum(expected[f] for f in ("-y", "+y", "-z", "+z")))
    _check(result.ledger["T_unscattered"], 10.0 ** (-A))


# ------------------------------------------------------------------------------ exact identities of the tally
def _counts(d, n=N_PHOTONS, step=5.0):
    c = np.asarray(d.photons_per_nm) * n * step
    k = np.rint(c)
    assert np.allclose(c, k, rtol=0, atol=1e-6)
    return k.astype(np.int64)


def test_whole_faces_partition_the_escapes(result):
    n = N_PHOTONS
    led = {k: round(v * n) for k, v in result.ledger.items()}
    tot = {f: round(result.detectors[f].total * n) for f in FACES}
    assert tot["-x"] == led["R_specular"] + led["R_diffuse"]
    assert tot["+x"] == led["T_unscattered"] + led["T_diffuse"]
    assert sum(tot[f] for f in ("-y", "+y", "-z", "+z")) == led["escaped_other"]
    assert sum(tot.values()) == n - led["absorbed"] - led["truncated"]
    fl = sum(round(result.detectors[f].fluorescence_total * n) for f in FACES)
    assert fl == led["fluorescence_escaped"]


def test_nested_apertures_and_cones(result):
    dets = result.detectors
    whole = _counts(dets["+z"])
    for r in NESTED_RADII:
        for t in NESTED_ANGLES:
            both = _counts(dets[f"r{r}_deg{t}"])
            # the intersection of aperture and cone is within each of them
            assert np.all(both <= _counts(dets[f"r{r}"])) and np.all(both <= _counts(dets[f"deg{t}"]))
    for small, large in zip(NESTED_RADII[:-1], NESTED_RADII[1:], strict=True):
        assert np.all(_counts(dets[f"r{small}"]) <= _counts(dets[f"r{large}"]))
        for t in NESTED_ANGLES:
            assert np.all(_counts(dets[f"r{small}_deg{t}"]) <= _counts(dets[f"r{large}_deg{t}"]))
    for small, large in zip(NESTED_ANGLES[:-1], NESTED_ANGLES[1:], strict=True):
        assert np.all(_counts(dets[f"deg{small}"]) <= _counts(dets[f"deg{large}"]))
    assert np.all(_counts(dets[f"r{NESTED_RADII[-1]}"]) <= whole)
    assert np.all(_counts(dets[f"deg{NESTED_ANGLES[-1]}"]) <= whole)
    # and strictly fewer somewhere (the nesting is not trivially equal)
    assert _counts(dets[f"r{NESTED_RADII[0]}"]).sum() < _counts(dets[f"r{NESTED_RADII[-1]}"]).sum() < whole.sum()


SLAB_IDENTITY_SCENES = {
    "scattering_slab": {
        "geometry": {"kind": "slab", "thickness_cm": 0.2, "n_medium": 1.4},
        "medium": {"absorption_per_cm": 1.0, "scattering_per_cm": 30.0, "anisotropy": 0.8},
    },
    "slab_with_slides_and_fluorescence": {
        "geometry": {"kind": "slab", "thickness_cm": 0.1, "n_medium": 1.33, "n_below": 1.2,
                     "slides": {"thickness_cm": 0.1, "n": 1.52}},
        "medium": {"absorption_per_cm": 0.5, "scattering_per_cm": 20.0, "anisotropy": -0.3, "fluorophores": [{
            "name": "dye", "concentration_M": 1e-4, "quantum_yield": 0.9,
            "extinction": {"wavelength_nm": [400.0, 500.0, 560.0], "per_M_per_cm": [1e4, 1e4, 0.0]},
            "emission": {"wavelength_nm": [500.0, 540.0, 650.0], "relative": [0.0, 1.0, 0.0]}}]},
    },
}


@pytest.mark.parametrize("name", sorted(SLAB_IDENTITY_SCENES))
def test_slab_whole_face_detectors_equal_ledger(name):
    n = 20_000
    scene = {**SLAB_IDENTITY_SCENES[name],
             "source": {"kind": "beam", "radius_cm": 0.05, "wavelength_nm": 450.0, "direction": [0.2, 0.0, 1.0]},
             "detectors": [{"name": "top", "face": "top"}, {"name": "bottom", "face": "bottom"},
                           {"name": "bottom_huge_aperture", "face": "bottom", "aperture_radius_cm": 1e6},
                           {"name": "bottom_small", "face": "bottom", "aperture_radius_cm": 0.1,
                            "acceptance_half_angle_deg": 20.0}],
             "spectral_grid": {"start_nm": 400.0, "stop_nm": 700.0, "step_nm": 5.0},
             "photons": n, "seed": 4, "shortcuts": False}  # the analog kernel: integer counts
    r = simulate(scene)
    led = {k: round(v * n) for k, v in r.ledger.items()}
    top = round(r.detectors["top"].total * n)
    bottom = round(r.detectors["bottom"].total * n)
    assert top == led["R_specular"] + led["R_diffuse"]
    assert bottom == led["T_unscattered"] + led["T_diffuse"]
    assert led["escaped_other"] == 0  # a slab has only two faces
    assert top + bottom + led["absorbed"] + led["truncated"] == n
    assert r.detectors["bottom_huge_aperture"].model_dump() == r.detectors["bottom"].model_dump()
    assert np.all(_counts(r.detectors["bottom_small"], n) <= _counts(r.detectors["bottom"], n))
    fl = round((r.detectors["top"].fluorescence_total + r.detectors["bottom"].fluorescence_total) * n)
    assert fl == led["fluorescence_escaped"]


def test_slab_whole_face_detectors_equal_ledger_weighted_kernel():
    """The same identities on the weighted elastic kernel (simulator/kernels/weighted.py), where every packet adds its
    weight: whole faces equal the ledger's escapes to rounding, and the ledger closes with the roulette entry."""
    n = 20_000
    scene = {**SLAB_IDENTITY_SCENES["scattering_slab"],
             "source": {"kind": "beam", "radius_cm": 0.05, "wavelength_nm": 450.0, "direction": [0.2, 0.0, 1.0]},
             "detectors": [{"name": "top", "face": "top"}, {"name": "bottom", "face": "bottom"},
                           {"name": "bottom_huge_aperture", "face": "bottom", "aperture_radius_cm": 1e6},
                           {"name": "bottom_small", "face": "bottom", "aperture_radius_cm": 0.1,
                            "acceptance_half_angle_deg": 20.0}],
             "spectral_grid": {"start_nm": 400.0, "stop_nm": 700.0, "step_nm": 5.0}, "photons": n, "seed": 4,
             "elastic_kernel": "weighted"}
    r = simulate(scene)
    assert r.plan.kernel == "weighted"
    led = r.ledger
    top, bottom = r.detectors["top"].total, r.detectors["bottom"].total
    assert top == pytest.approx(led["R_specular"] + led["R_diffuse"], rel=1e-12)
    assert bottom == pytest.approx(led["T_unscattered"] + led["T_diffuse"], rel=1e-12)
    assert led["escaped_other"] == 0.0
    assert top + bottom + led["absorbed"] + led["truncated"] + led["roulette"] == pytest.approx(1.0, abs=1e-12)
    assert r.detectors["bottom_huge_aperture"].model_dump() == r.detectors["bottom"].model_dump()
    small = np.asarray(r.detectors["bottom_small"].photons_per_nm)
    assert np.all(small <= np.asarray(r.detectors["bottom"].photons_per_nm) * (1 + 1e-12))
    assert 0 < small.sum() < np.sum(r.detectors["bottom"].photons_per_nm)


def test_clear_slab_multiple_reflections_in_narrow_detectors():
    """A clear absorbing slab (n = 1.5 in air) at normal incidence: all light stays on the axis and normal, so a tiny
    aperture with a 1-degree cone sees all of it. Incoherent multiple reflections between the two faces (geometric
    series; e.g. Prahl, "Inverse adding-doubling" manual, or any optics text) with R = ((n-1)/(n+1))^2 (Born & Wolf,
    section 1.5) and single-pass transmittance T = exp(-mu_a d):
        R_specular = R,  R_diffuse = (1-R)^2 R T^2 / (1 - R^2 T^2),  T_unscattered = (1-R)^2 T / (1 - R^2 T^2)."""
    n_ph = 100_000
    n, mu_a, d = 1.5, 5.0, 0.1
    scene = {
        "geometry": {"kind": "slab", "thickness_cm": d, "n_medium": n},
        "medium": {"absorption_per_cm": mu_a},
        "source": {"kind": "pencil", "wavelength_nm": 500.0},
        "detectors": [{"name": "top", "face": "top", "aperture_radius_cm": 1e-3, "acceptance_half_angle_deg": 1.0},
                      {"name": "bottom", "face": "bottom", "aperture_radius_cm": 1e-3,
                       "acceptance_half_angle_deg": 1.0},
                      {"name": "bottom_off_axis", "face": "bottom", "aperture_radius_cm": 0.1,
                       "centre_cm": [0.5, 0.0, d]}],
        "spectral_grid": {"start_nm": 500.0, "stop_nm": 500.0, "step_nm": 1.0},
        "photons": n_ph,
        "seed": 17,
    }
    r = simulate(scene)
    R = ((n - 1) / (n + 1)) ** 2
    T = math.exp(-mu_a * d)
    denom = 1.0 - R * R * T * T
    _check(r.ledger["R_specular"], R, n_ph, 0.0)
    _check(r.ledger["R_diffuse"], (1 - R) ** 2 * R * T * T / denom, n_ph, 0.0)
    _check(r.ledger["T_unscattered"], (1 - R) ** 2 * T / denom, n_ph, 0.0)
    assert r.ledger["T_diffuse"] == 0.0 and r.ledger["truncated"] == 0.0
    led = {k: round(v * n_ph) for k, v in r.ledger.items()}
    assert round(r.detectors["top"].total * n_ph) == led["R_specular"] + led["R_diffuse"]
    assert round(r.detectors["bottom"].total * n_ph) == led["T_unscattered"]
    assert r.detectors["bottom_off_axis"].total == 0.0


# ------------------------------------------------------------------------------ entry through any face
@pytest.mark.parametrize("face, axis", [("+x", 0), ("+y", 1), ("-z", 2)])
def test_entry_face_and_opposite_detector(face, axis):
    """A clear absorbing, index-matched box of size (1, 2, 3) cm lit through ``face``: the beam crosses the box along
    ``axis``, so T_unscattered = exp(-mu_a L_axis) (Beer-Lambert), all of it on the opposite face."""
    n_ph = 50_000
    mu_a = 0.5
    size = (1.0, 2.0, 3.0)
    opposite = ("-" if face[0] == "+" else "+") + face[1]
    scene = {
        "geometry": {"kind": "cuvette", "inner_size_cm": list(size), "n_medium": 1.0, "n_outside": 1.0},
        "medium": {"absorption_per_cm": mu_a},
        "source": {"kind": "pencil", "wavelength_nm": 500.0, "face": face},
        "detectors": [{"name": f, "face": f} for f in FACES],
        "spectral_grid": {"start_nm": 500.0, "stop_nm": 500.0, "step_nm": 1.0},
        "photons": n_ph,
        "seed": 31,
    }
    r = simulate(scene)
    t = math.exp(-mu_a * size[axis])
    _check(r.ledger["T_unscattered"], t, n_ph, 0.0)
    assert r.ledger["T_unscattered"] + r.ledger["absorbed"] == pytest.approx(1.0, abs=1e-12)
    assert r.detectors[opposite].total == r.ledger["T_unscattered"]
    assert all(r.detectors[f].total == 0.0 for f in FACES if f != opposite)


def test_slab_lit_from_below_mirrors_slab_lit_from_above():
    """Mirror symmetry z -> d - z: a slab lit through "bottom" with the ambient indices swapped must give the same
    ledger (in distribution) as the slab lit through "top". Independent seeds; difference within 4 sd."""
    n_ph = 40_000
    base = {
        "geometry": {"kind": "slab", "thickness_cm": 0.1, "n_medium": 1.4, "n_above": 1.0, "n_below": 1.5},
        "medium": {"absorption_per_cm": 2.0, "scattering_per_cm": 40.0, "anisotropy": 0.7},
        "source": {"kind": "pencil", "wavelength_nm": 500.0, "direction": [0.3, 0.0, 1.0]},
        "detectors": [{"name": "top", "face": "top"}, {"name": "bottom", "face": "bottom"}],
        "spectral_grid": {"start_nm": 500.0, "stop_nm": 500.0, "step_nm": 1.0},
        "photons": n_ph,
        "seed": 1,
    }
    mirrored = {**base, "seed": 2,
                "geometry": {**base["geometry"], "n_above": 1.5, "n_below": 1.0},
                "source": {**base["source"], "face": "bottom", "direction": [0.3, 0.0, -1.0]}}
    a, b = simulate(base), simulate(mirrored)
    for key in ("R_specular", "R_diffuse", "T_unscattered", "T_diffuse", "absorbed"):
        pa, pb = a.ledger[key], b.ledger[key]
        sd = math.hypot(a.ledger_stderr[key], b.ledger_stderr[key])
        assert abs(pa - pb) < 4 * sd + 1e-12, (key, pa, pb, sd)
    # entry/opposite roles follow the source face
    assert a.detectors["top"].total == pytest.approx(a.ledger["R_specular"] + a.ledger["R_diffuse"], abs=1e-12)
    assert b.detectors["bottom"].total == pytest.approx(b.ledger["R_specular"] + b.ledger["R_diffuse"], abs=1e-12)
    assert b.detectors["top"].total == pytest.approx(b.ledger["T_unscattered"] + b.ledger["T_diffuse"], abs=1e-12)


# ------------------------------------------------------------------------------ beam footprint and source spectra
@pytest.mark.parametrize("tilt_deg", [0.0, 40.0])
def test_beam_footprint_in_aperture(tilt_deg):
    """A uniform (top-hat) beam of radius R through a clear slab with n = 1 everywhere: rays are straight lines, and
    the footprint on any plane z = const is the beam disk projected along the beam, an ellipse of semi-axes R and
    R / cos(tilt), centred at (z tan(tilt), 0). A detector aperture of radius r <= R centred on it lies inside the
    ellipse, so it collects the area fraction r^2 cos(tilt) / R^2 of the transmitted light, T = exp(-mu_a d/cos)."""
    n_ph = 50_000
    R, r, d, mu_a = 0.4, 0.25, 0.3, 1.0
    tilt = math.radians(tilt_deg)
    x_exit = d * math.tan(tilt)
    scene = {
        "geometry": {"kind": "slab", "thickness_cm": d, "n_medium": 1.0},
        "medium": {"absorption_per_cm": mu_a},
        "source": {"kind": "beam", "radius_cm": R, "wavelength_nm": 500.0,
                   "direction": [math.sin(tilt), 0.0, math.cos(tilt)]},
        "detectors": [{"name": "entry", "face": "top", "aperture_radius_cm": r},
                      {"name": "exit", "face": "bottom", "aperture_radius_cm": r, "centre_cm": [x_exit, 0.0, d]},
                      {"name": "exit_all", "face": "bottom"}],
        "spectral_grid": {"start_nm": 500.0, "stop_nm": 500.0, "step_nm": 1.0},
        "photons": n_ph,
        "seed": 12,
    }
    res = simulate(scene)
    t = math.exp(-mu_a * d / math.cos(tilt))
    _check(res.ledger["T_unscattered"], t, n_ph, 0.0)
    _check(res.detectors["exit"].total, t * r * r * math.cos(tilt) / (R * R), n_ph, 0.0)
    assert res.detectors["exit_all"].total == res.ledger["T_unscattered"]
    assert res.detectors["entry"].total == 0.0  # nothing comes back: no interface, no scattering


@pytest.mark.parametrize("quantity", ["photon", "power"])
def test_transmitted_spectrum_of_a_spectral_source(quantity):
    """Through a clear, non-absorbing, index-matched cube the whole source spectrum arrives on "+x". Its photon
    distribution over the grid is the bin integral of the source's linear interpolant (simulator.lower docstring);
    for quantity "power" the photon spectrum is power x wavelength (photon energy h c / lambda), which for a
    constant power spectrum is exactly proportional to lambda."""
    n_ph = 100_000
    if quantity == "photon":
        spectrum = {"wavelength_nm": [420.0, 440.0, 450.0, 480.0], "values": [0.0, 3.0, 1.0, 2.0]}

        def density(lam):
            return np.interp(lam, spectrum["wavelength_nm"], spectrum["values"], left=0.0, right=0.0)
    else:
        spectrum = {"wavelength_nm": [420.0, 480.0], "values": [1.0, 1.0], "quantity": "power"}

        def density(lam):
            return np.where((lam >= 420.0) & (lam <= 480.0), lam, 0.0)
    step = 4.0
    scene = {
        "geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.0], "n_medium": 1.0, "n_outside": 1.0},
        "source": {"kind": "pencil", "spectrum": spectrum},
        "detectors": [{"name": "through", "face": "+x"}],
        "spectral_grid": {"start_nm": 400.0, "stop_nm": 500.0, "step_nm": step},
        "photons": n_ph,
        "seed": 77,
    }
    res = simulate(scene)
    assert res.ledger["T_unscattered"] == 1.0
    det = res.detectors["through"]
    counts = _counts(det, n_ph, step)
    assert counts.sum() == n_ph
    centres = np.asarray(det.wavelength_nm)
    # reference: bin integrals of the density by a fine midpoint rule (the density is piecewise linear, error tiny)
    fine = 2000
    mass = np.array([np.mean(density(c - step / 2 + step * (np.arange(fine) + 0.5) / fine)) for c in centres])
    p = mass / mass.sum()
    sd = np.sqrt(n_ph * p * (1 - p))
    assert np.all(counts[p == 0] == 0)
    assert np.all(np.abs(counts - n_ph * p) <= 4 * sd + 1e-3 * n_ph * p + 1e-9), (
        np.abs(counts - n_ph * p) / (sd + 1e-300))
    # energy: the launched photons' mean energy is <1/lambda>; all of it is transmitted
    assert res.energy_ledger["T_unscattered"] == pytest.approx(1.0, abs=1e-12)
