"""Property-based extremes (issue 7, item 4): hypothesis over the whole valid scene space.

Strategies (see ``scenes``): slabs (with or without slides, ambient indices above and below) and cuvettes (with or
without walls, any inner size), optical thickness 1e-6 to 1e4 along the source's axis, albedo 0 to 1, g to
+-0.999 (a number or a spectrum), concentrations 0 and 1e-12 to 1 M with extinction and emission spectra that have
zero stretches (emission scaled by up to 1e+-300), refractive indices 1 to 2.5 for every medium (so index ratios up
to 2.5), pencil and top-hat beams entering any face, along the normal, obliquely or at grazing incidence (cosine to
the normal down to 1e-7, below the 1e-6 that validation accepts), line and spectral sources (photon or power), a
grid of one bin or up to 40, 0-3 detectors (apertures, acceptance cones, off-centre), both estimators.

Properties: a scene validates or fails with a ValueError that says what is wrong (never another exception); a
valid scene runs within a time bound to a result with no NaN or infinity anywhere, closed ledgers (forward
estimator), bounded work per photon; and the physics that must hold does: more absorption never transmits more,
a mirrored cuvette gives the mirrored result, and the g -> 0 limit meets g = 0.

Statistics: N_SIGMA = 4 throughout. Same-seed comparisons (absorption, g) are of correlated estimates, so they
use 4 (se + se'), a bound on the difference's standard deviation for any correlation; the mirror comparison runs
the mirrored scene with another seed (independent) and uses the pooled binomial error for photon fractions.

Photon counts are small (200-2000 forward photons an example, 200-400 where fluorescence can feed light trapped by
total internal reflection, 200 paths for the path estimator); ``derandomize=True`` (and no example database)
makes the suite the same on every run. About 30 s on one core, after the kernels are compiled.

Found by this suite: relative spectra whose area (or photon flux, for a power spectrum) overflows double precision
were accepted and sampled from a NaN or fallback distribution; see the tests at the end.
"""

from __future__ import annotations

import copy
import json
import math
import threading

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError
from test_extremes import _walk  # the shared walker over every number of a result

from simulator import Scene, simulate, warmup
from simulator.checks import LEDGER_TOLERANCE
from simulator.lower import lower_scene
from simulator.planner import plan_scene

N_SIGMA = 4.0
MAX_SECONDS = 30.0
"""Wall-time bound of one simulation. Most examples take milliseconds; the slowest seen (a search that steered
towards slow scenes) took 4 s: 200 path-estimator paths in a slab with slides whose light is trapped by total
internal reflection, each trapped path running the 1e5 interface events of ``lower.MAX_INTERFACE_STREAK``."""
CUVETTE_FACES = ("-x", "+x", "-y", "+y", "-z", "+z")
SLAB_FACES = ("top", "bottom")
SETTINGS = {"deadline": None, "derandomize": True, "database": None, "print_blob": True,
            "suppress_health_check": [HealthCheck.too_slow, HealthCheck.data_too_large]}


@pytest.fixture(scope="module", autouse=True)
def _compiled():
    """Compile (or load) both estimators' kernels outside the timed examples."""
    warmup()
    simulate({"geometry": {"kind": "cuvette", "inner_size_cm": [1, 1, 1], "n_medium": 1.33},
              "medium": {"scattering_per_cm": 1.0, "fluorophores": [{
                  "name": "d", "concentration_M": 1e-5, "quantum_yield": 1.0,
                  "extinction": {"wavelength_nm": [400, 600], "per_M_per_cm": [1e4, 1e4]},
                  "emission": {"wavelength_nm": [400, 600], "relative": [1, 1]}}]},
              "source": {"kind": "pencil", "wavelength_nm": 500.0}, "detectors": [{"name": "s", "face": "+y"}],
              "spectral_grid": {"start_nm": 500, "stop_nm": 500, "step_nm": 200}, "photons": 10,
              "max_fluorescence_events": 1, "estimator": "path_fluorescence"}, threads=1)


# ====================================================================================================== strategies
def with_ends(inner: st.SearchStrategy[float], ends: list[float]) -> st.SearchStrategy[float]:
    """``inner``, and the listed extreme values a quarter of the time."""
    return st.one_of(inner, inner, inner, st.sampled_from(ends))


def log_uniform(lo: float, hi: float) -> st.SearchStrategy[float]:
    """Log-uniform on [lo, hi], the endpoints a quarter of the time."""
    inner = st.floats(math.log10(lo), math.log10(hi)).map(lambda e: min(hi, max(lo, 10.0 ** e)))
    return with_ends(inner, [lo, hi])


OPTICAL_THICKNESS = log_uniform(1e-6, 1e4)
ALBEDO = with_ends(st.floats(0.0, 1.0), [0.0, 1.0])
QUANTUM_YIELD = with_ends(st.floats(0.01, 1.0), [0.0, 1.0])
ANISOTROPY = with_ends(st.floats(-0.999, 0.999), [0.0, 0.999, -0.999])
CONCENTRATION = with_ends(log_uniform(1e-12, 1.0), [0.0])
INDEX = with_ends(st.floats(1.0, 2.5), [1.0, 1.33, 1.5, 2.5])
SCALE = st.one_of(st.just(1.0), log_uniform(1e-300, 1e300))
"""Scale of relative (emission, source) spectra: "any scale" means any."""


@st.composite
def grids(draw) -> dict:
    """A grid of one bin (a third of the time) or 2-40 bins, anywhere in 100-92 000 nm (mostly the visible)."""
    n_bins = draw(st.one_of(st.just(1), st.integers(2, 40)))
    step = draw(log_uniform(0.01, 50.0))
    start = draw(st.one_of(st.floats(300.0, 800.0), st.just(100.0), st.floats(100.0, 90_000.0)))
    return {"start_nm": start, "stop_nm": start + (n_bins - 1) * step, "step_nm": step}


def window(grid: dict) -> tuple[float, float]:
    """The wavelengths a spectrum may use: the grid's edges, within the scene's 100-100 000 nm."""
    half = 0.5 * grid["step_nm"]
    return max(100.0, grid["start_nm"] - half), min(100_000.0, grid["stop_nm"] + half)


@st.composite
def shapes(draw, lo: float, hi: float, *, span: bool = False) -> tuple[list[float], list[float]]:
    """2-8 strictly increasing wavelengths in [lo, hi] (the ends when ``span``) and values in [0, 1], with zero
    stretches (each value is 0 with probability ~1/2), at least one positive."""
    k = draw(st.integers(2, 8))
    xs = sorted(set(draw(st.lists(st.floats(lo, hi), min_size=k, max_size=k))))
    if span:
        xs = sorted({lo, hi, *xs})
    if len(xs) < 2:
        xs = [lo, hi]
    values = draw(st.lists(st.one_of(st.just(0.0), st.floats(1e-3, 1.0)), min_size=len(xs), max_size=len(xs)))
    if not any(v > 0 for v in values):
        values[draw(st.integers(0, len(xs) - 1))] = 1.0
    return xs, values


@st.composite
def fluorophores(draw, name: str, grid: dict, length_cm: float) -> dict:
    """A dye: extinction with zero stretches anywhere near the grid (half the time positive over the whole grid,
    so that it absorbs the source), emission with zero stretches inside the grid at any scale, quantum yield 0 to
    1, concentration 0 or 1e-12 to 1 M (half the time set by an absorbance of 1e-4 to 1e3 over ``length_cm``)."""
    lo, hi = window(grid)
    ex_x, ex_v = draw(shapes(max(100.0, lo - 100.0), min(100_000.0, hi + 100.0)))
    if draw(st.booleans()):  # absorbs everywhere on the grid, zero stretches beyond it
        ex_x, ex_v = draw(shapes(lo, hi, span=True))
        ex_v = [0.5 + 0.5 * v for v in ex_v]
    peak = draw(log_uniform(10.0, 1e6))
    em_x, em_v = draw(shapes(lo, hi))
    scale = draw(SCALE)
    if draw(st.sampled_from([False, False, True])):
        conc = draw(CONCENTRATION)
    else:
        conc = min(1.0, max(1e-12, draw(log_uniform(1e-4, 1e3)) / (peak * length_cm)))
    return {"name": name, "concentration_M": conc, "quantum_yield": draw(QUANTUM_YIELD),
            "extinction": {"wavelength_nm": ex_x, "per_M_per_cm": [peak * v for v in ex_v]},
            "emission": {"wavelength_nm": em_x, "relative": [min(1e300, scale * v) for v in em_v]}}


def inward_normal(kind: str, face: str) -> tuple[int, float]:
    """(axis, sign of the inward normal) of a face."""
    if kind == "slab":
        return 2, (1.0 if face == "top" else -1.0)
    axis = "xyz".index(face[1])
    return axis, (1.0 if face[0] == "-" else -1.0)


@st.composite
def directions(draw, kind: str, face: str) -> list[float] | None:
    """None (the inward normal), oblique, or grazing: cosine to the normal log-uniform in [1e-7, 1e-2]."""
    how = draw(st.sampled_from(["normal", "oblique", "grazing"]))
    if how == "normal":
        return None
    cos_t = draw(st.floats(1e-3, 1.0)) if how == "oblique" else draw(log_uniform(1e-7, 1e-2))
    phi = draw(st.floats(0.0, 2.0 * math.pi))
    axis, sign = inward_normal(kind, face)
    a1, a2 = (axis + 1) % 3, (axis + 2) % 3
    sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
    d = [0.0, 0.0, 0.0]
    d[axis] = sign * cos_t
    d[a1] = sin_t * math.cos(phi)
    d[a2] = sin_t * math.sin(phi)
    return d


def half_extents(geometry: dict, face: str) -> tuple[float, float]:
    """Half-extents of a face's outer surface along its two in-plane axes (2 cm for a slab's infinite face)."""
    if geometry["kind"] == "slab":
        return 2.0, 2.0
    axis = "xyz".index(face[1])
    t = geometry.get("wall_thickness_cm", 0.0)
    size = geometry["inner_size_cm"]
    return tuple(0.5 * size[a] + t for a in range(3) if a != axis)


@st.composite
def face_points(draw, geometry: dict, face: str) -> list[float] | None:
    """None (the face centre) or the in-plane coordinates of a point on the face."""
    if draw(st.booleans()):
        return None
    h1, h2 = half_extents(geometry, face)
    return [draw(st.floats(-h1, h1)), draw(st.floats(-h2, h2))]


@st.composite
def geometries(draw, kind: str) -> dict:
    if kind == "slab":
        g = {"kind": "slab", "thickness_cm": draw(log_uniform(1e-3, 10.0)), "n_medium": draw(INDEX)}
        if draw(st.booleans()):
            g["slides"] = {"thickness_cm": draw(log_uniform(1e-3, 0.5)), "n": draw(INDEX)}
        for side in ("n_above", "n_below"):
            if draw(st.booleans()):
                g[side] = draw(INDEX)
        return g
    g = {"kind": "cuvette", "inner_size_cm": [draw(log_uniform(0.05, 3.0)) for _ in range(3)],
         "n_medium": draw(INDEX), "n_outside": draw(INDEX)}
    if draw(st.booleans()):
        g["wall_thickness_cm"] = draw(log_uniform(1e-3, 0.3))
        g["n_wall"] = draw(INDEX)
    return g


def path_length_cm(geometry: dict, face: str) -> float:
    """Thickness of the medium along the source face's normal (the length the optical thickness refers to)."""
    if geometry["kind"] == "slab":
        return geometry["thickness_cm"]
    return geometry["inner_size_cm"]["xyz".index(face[1])]


@st.composite
def scenes(draw, *, kind: str | None = None, source_face: str | None = None, estimator: str | None = None,
           scattering: bool | None = None, spectral_coefficients: bool = True) -> dict:
    """A scene from the whole valid space (and a little beyond it: grazing cosines under 1e-6, path estimators
    without apertures, beams wider than a cuvette face, which must fail validation clearly).

    ``kind``, ``source_face``, ``estimator`` fix those choices; ``scattering`` True forces mu_s > 0 (a number)
    and a numeric g; ``spectral_coefficients`` False keeps mu_a, mu_s and g numbers."""
    kind = kind or draw(st.sampled_from(["slab", "cuvette"]))
    faces = SLAB_FACES if kind == "slab" else CUVETTE_FACES
    geometry = draw(geometries(kind))
    grid = draw(grids())
    lo, hi = window(grid)
    if estimator is None:
        estimator = draw(st.sampled_from(["forward"] * 4 + ["path_fluorescence"]))

    # -------------------------------------------------------------------------------- light
    face = source_face or draw(st.one_of(st.just(faces[0]), st.sampled_from(faces)))
    source = {"kind": draw(st.sampled_from(["pencil", "beam"]))}
    if source["kind"] == "beam":
        source["radius_cm"] = draw(log_uniform(1e-4, 1.0))
    if draw(st.booleans()):
        source["wavelength_nm"] = draw(st.floats(lo, hi))
    else:
        xs, vs = draw(shapes(lo, hi))
        scale = draw(SCALE)
        source["spectrum"] = {"wavelength_nm": xs, "values": [min(1e300, scale * v) for v in vs],
                              "quantity": draw(st.sampled_from(["photon", "power"]))}
    if face != faces[0] or draw(st.booleans()):
        source["face"] = face
    direction = draw(directions(kind, face))
    if direction is not None:
        source["direction"] = direction
    position = draw(face_points(geometry, face))
    if position is not None:
        source["position_cm"] = position

    # -------------------------------------------------------------------------------- medium
    tau = draw(OPTICAL_THICKNESS)
    albedo = draw(st.floats(1e-3, 1.0)) if scattering else draw(ALBEDO)
    mu_t = tau / path_length_cm(geometry, face)
    mu_a, mu_s = (1.0 - albedo) * mu_t, albedo * mu_t
    medium: dict = {"absorption_per_cm": mu_a, "scattering_per_cm": mu_s, "anisotropy": draw(ANISOTROPY)}
    if spectral_coefficients and not scattering:
        if draw(st.sampled_from([False] * 3 + [True])):
            xs, vs = draw(shapes(lo, hi, span=True))
            medium["absorption_per_cm"] = {"wavelength_nm": xs, "values": [mu_a * v for v in vs]}
        if draw(st.sampled_from([False] * 3 + [True])):
            medium["scattering_per_cm"] = {"at_500nm_per_cm": mu_s, "power": draw(st.floats(-4.0, 4.0))}
        if draw(st.sampled_from([False] * 3 + [True])):
            xs, _ = draw(shapes(lo, hi, span=True))
            medium["anisotropy"] = {"wavelength_nm": xs, "values": [draw(ANISOTROPY) for _ in xs]}
    n_fl = draw(st.sampled_from([1, 0, 2, 1]))
    length = path_length_cm(geometry, face)
    medium["fluorophores"] = [draw(fluorophores(f"dye{i}", grid, length)) for i in range(n_fl)]

    # -------------------------------------------------------------------------------- detectors
    n_det = draw(st.integers(1 if estimator == "path_fluorescence" else 0, 3))
    detectors = []
    for k in range(n_det):
        det_face = draw(st.sampled_from(faces))
        det = {"name": f"det{k}", "face": det_face}
        if (estimator == "path_fluorescence" and kind == "slab" and draw(st.sampled_from([True] * 9 + [False]))) \
                or draw(st.booleans()):
            det["aperture_radius_cm"] = draw(log_uniform(1e-3, 2.0))
        if draw(st.booleans()):
            det["acceptance_half_angle_deg"] = draw(st.floats(1.0, 90.0))
        centre = draw(face_points(geometry, det_face))
        if centre is not None:
            det["centre_cm"] = centre
        detectors.append(det)

    # -------------------------------------------------------------------------------- Monte Carlo
    fluorescent = any(f["concentration_M"] > 0 and f["quantum_yield"] > 0 for f in medium["fluorophores"])
    scene = {"geometry": geometry, "medium": medium, "source": source, "detectors": detectors,
             "spectral_grid": grid, "seed": draw(st.integers(0, 2**31)),
             "chunk_photons": draw(st.sampled_from([64, 500, 16_384])), "estimator": estimator}
    if estimator == "path_fluorescence":
        # work per path is up to ~cap^2 x beam segments (a walk for the scattered fluence at each collision)
        scene["photons"] = 200
        scene["max_interactions_per_photon"] = draw(st.integers(10, 100))
        scene["max_fluorescence_events"] = draw(st.sampled_from([1] * 9 + [None, 0, 2]))
    else:
        # light trapped by total internal reflection costs up to 1e5 interface events a photon: fewer photons
        # where fluorescence (isotropic, possibly at clear wavelengths) can put light there
        scene["photons"] = draw(st.integers(200, 400) if fluorescent else st.integers(200, 2000))
        scene["max_interactions_per_photon"] = int(draw(log_uniform(10, 2000)))
        scene["max_fluorescence_events"] = draw(st.sampled_from([None, 1, 3, 0]))
        # the weighted elastic kernel where nothing fluoresces: the planner's choice in clear media, forced here
        # in a third of the examples (it is the user's choice in scattering media)
        scene["elastic_kernel"] = draw(st.sampled_from(["auto", "auto", "weighted"]))
    return scene


# ====================================================================================================== helpers
_hung: list[threading.Thread] = []


def validate(scene: dict) -> Scene | None:
    """The validated scene, or None after checking that a rejection is a ValueError that names the problem."""
    try:
        return Scene.model_validate(copy.deepcopy(scene))
    except ValueError as err:  # pydantic's ValidationError is a ValueError; anything else fails the test
        msg = str(err)
        assert msg.strip(), "empty validation message"
        if isinstance(err, ValidationError):
            assert err.errors() and all(e["msg"].strip() for e in err.errors()), msg
        first = err.errors()[0]["msg"] if isinstance(err, ValidationError) else msg
        event(f"rejected: {first[:70]}")
        return None


def run(scene: dict):
    """``simulate(scene)`` on one thread, failing (not hanging) the test if it runs past ``MAX_SECONDS``.

    The kernels release the GIL, so the run goes to a daemon thread that is waited on with a timeout (a numba
    kernel cannot be interrupted; a hung one is left spinning and later examples fail at once)."""
    if any(t.is_alive() for t in _hung):
        pytest.fail("an earlier example is still running past the time bound")
    box: dict = {}

    def target():
        try:
            box["result"] = simulate(scene, threads=1)
        except BaseException as err:  # noqa: BLE001 (re-raised in the test's thread)
            box["error"] = err

    worker = threading.Thread(target=target, daemon=True)
    worker.start()
    worker.join(MAX_SECONDS)
    if worker.is_alive():
        _hung.append(worker)
        pytest.fail(f"simulate did not finish within {MAX_SECONDS:g} s: {json.dumps(scene)}")
    if "error" in box:
        raise box["error"]
    return box["result"]


def check_lowered(valid: Scene) -> None:
    """The kernel inputs of a validated scene hold no NaN (infinity is legitimate there: a slab's lateral bounds,
    a whole-face aperture), every sampling CDF ends at 1, and the planner can plan it."""
    ki = lower_scene(valid)
    for name, value in ki._asdict().items():
        if isinstance(value, np.ndarray) and value.dtype.kind == "f":
            assert not np.isnan(value).any(), (name, value)
    for name in ("source_cdf", "emission_cdf", "interact_cdf"):
        cdf = getattr(ki, name)
        assert cdf.size == 0 or (np.all(np.diff(cdf, axis=-1) >= -1e-12) and np.all(cdf[..., -1] == 1.0)), (name, cdf)
    plan_scene(valid, ki)


def check_result(scene: dict, r) -> None:
    """Every number finite, ledgers closed (forward estimator), work bounded, detector tallies sane."""
    bad = [(p, v) for p, v in _walk(r.model_dump()) if not math.isfinite(v)]
    assert not bad, bad[:10]
    assert r.elapsed_s < MAX_SECONDS
    assert all(math.isfinite(v) and v >= 0 for v in r.work.values()), r.work
    if scene["estimator"] == "forward":
        assert r.provenance.photons == scene["photons"]
        photon = sum(v for k, v in r.ledger.items() if k != "fluorescence_escaped")
        energy = sum(v for k, v in r.energy_ledger.items() if k != "fluorescence_escaped")
        assert abs(photon - 1.0) <= LEDGER_TOLERANCE, r.ledger
        assert abs(energy - 1.0) <= LEDGER_TOLERANCE, r.energy_ledger
        assert all(0.0 <= v <= 1.0 for k, v in r.ledger.items() if k != "roulette"), r.ledger
        assert all(v >= 0.0 for v in r.ledger_stderr.values()), r.ledger_stderr
        # Russian roulette (weighted elastic kernel only) removes and adds weight: zero in expectation
        assert abs(r.ledger["roulette"]) <= N_SIGMA * r.ledger_stderr["roulette"] + 1e-15, r.ledger
        if r.plan.kernel == "analog":
            assert r.ledger["roulette"] == 0.0
        # every energy share but the Stokes loss is >= 0; the Stokes loss is negative where emission is bluer than
        # the light absorbed (anti-Stokes: an emission spectrum overlapping the excitation, or a line source above
        # its bin's centre, the wavelength that fluorescence in that bin is given)
        assert all(v >= -1e-12 for k, v in r.energy_ledger.items() if k not in ("stokes_loss", "roulette")), \
            r.energy_ledger
        # work per photon: the interaction cap holds (the photon over it is truncated at cap + 1)
        assert r.work["interactions_per_photon"] <= scene["max_interactions_per_photon"] + 1, r.work
        if r.ledger["truncated"] > 0:
            assert any("truncated" in w for w in r.warnings), r.warnings
        assert all(c.passed for c in r.checks.energy if "ledger closes" in c.name), r.checks.energy
        for name, d in r.detectors.items():
            assert d.total <= 1.0 and d.fluorescence_total <= d.total + 1e-15, name
    else:
        assert r.ledger == {} and r.fluorophores == {}
    for name, d in r.detectors.items():
        assert all(x >= 0 for x in d.photons_per_nm), name
        assert d.total >= 0 and d.total_stderr >= 0, name


def transmitted(r, photons: int) -> tuple[float, float]:
    """Transmitted fraction T (unscattered + diffuse) and its standard error: binomial on the analog kernel; on the
    weighted elastic kernel the sum of the two parts' errors (a bound for any correlation)."""
    t = r.ledger["T_unscattered"] + r.ledger["T_diffuse"]
    if r.plan.kernel != "analog":
        return t, r.ledger_stderr["T_unscattered"] + r.ledger_stderr["T_diffuse"]
    return t, math.sqrt(max(t * (1.0 - t), 0.0) / max(photons - 1, 1))


def signals(r) -> dict[str, tuple[float, float]]:
    """Every estimate of a result that a physical symmetry must preserve, with its standard error."""
    out = {f"ledger.{k}": (v, r.ledger_stderr[k]) for k, v in r.ledger.items()}
    for name, d in r.detectors.items():
        out[f"{name}.total"] = (d.total, d.total_stderr)
        out[f"{name}.fluorescence_total"] = (d.fluorescence_total, d.fluorescence_total_stderr)
    for name, f in r.fluorophores.items():
        out[f"{name}.absorbed"] = (f.absorbed, f.absorbed_stderr)
        out[f"{name}.emitted"] = (f.emitted, f.emitted_stderr)
    return out


def features(scene: dict, r) -> list[str]:
    """Labels of what an accepted example exercised (shown by ``--hypothesis-show-statistics``)."""
    g, src, grid = scene["geometry"], scene["source"], scene["spectral_grid"]
    axis = 2 if g["kind"] == "slab" else "xyz".index((src.get("face") or "-x")[1])
    out = [f"{g['kind']} {scene['estimator']}"]
    if g.get("slides") or g.get("wall_thickness_cm"):
        out.append("slides or walls")
    if grid["start_nm"] == grid["stop_nm"]:
        out.append("one-bin grid")
    if "direction" in src and abs(src["direction"][axis]) < 1e-2:
        out.append("grazing incidence (cos < 1e-2)")
    if src["kind"] == "beam":
        out.append("top-hat beam")
    if "spectrum" in src:
        out.append("spectral source")
    if any(f["concentration_M"] > 0 and f["quantum_yield"] > 0 for f in scene["medium"]["fluorophores"]):
        out.append("fluorescent")
    if r.ledger.get("truncated", 0) > 0:
        out.append("some photons truncated")
    if r.ledger.get("fluorescence_escaped", 0) > 0 or any(d.fluorescence_total > 0 for d in r.detectors.values()):
        out.append("fluorescence detected or escaped")
    return out


# ====================================================================================================== properties
@settings(max_examples=250, **SETTINGS)
@given(scene=scenes())
def test_scene_validates_or_fails_clearly_and_runs_clean(scene):
    """Validation accepts the scene or names the problem (ValueError); an accepted scene runs within the time
    bound to a finite result with closed ledgers and bounded work."""
    valid = validate(scene)
    if valid is None:
        return
    check_lowered(valid)
    r = run(scene)
    check_result(scene, r)
    for label in features(scene, r):
        event(label)


JUNK = st.one_of(st.none(), st.booleans(), st.integers(-3, 3), st.sampled_from([1e-320, -1e308, 1e308, 10**30]),
                 st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=4),
                 st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4),
                 st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))


def _leaves(obj, path=()):
    """Every (path, value) of a nested dict/list, containers included."""
    yield path, obj
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _leaves(v, (*path, i))


@settings(max_examples=200, **SETTINGS)
@given(scene=scenes(), data=st.data())
def test_corrupted_scene_fails_with_a_value_error(scene, data):
    """One field of a valid-space scene replaced by junk (NaN, inf, a string, a list, ...): validation raises a
    ValueError, or what it accepts lowers to kernel inputs without NaN and gets a plan."""
    paths = [p for p, _ in _leaves(scene) if p]
    path = data.draw(st.sampled_from(paths))
    node = scene
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = data.draw(JUNK)
    valid = validate(scene)
    if valid is None:
        return
    check_lowered(valid)


@settings(max_examples=80, **SETTINGS)
@given(scene=scenes(), extra=log_uniform(1e-3, 10.0))
def test_more_absorption_never_transmits_more(scene, extra):
    """mu_a' = mu_a + delta (delta * L from 1e-3 to 10, every wavelength): the transmitted fraction and every
    detector's signal must not grow. Same seed (common random numbers): the difference of two correlated estimates
    has a standard deviation of at most the sum of theirs (Cauchy-Schwarz), so the bound is 4 (se + se')."""
    if validate(scene) is None:
        return
    more = copy.deepcopy(scene)
    face = scene["source"].get("face") or ("top" if scene["geometry"]["kind"] == "slab" else "-x")
    delta = extra / path_length_cm(scene["geometry"], face)
    mu_a = more["medium"]["absorption_per_cm"]
    if isinstance(mu_a, dict):
        mu_a["values"] = [v + delta for v in mu_a["values"]]
    else:
        more["medium"]["absorption_per_cm"] = mu_a + delta
    base, absorbing = run(scene), run(more)
    check_result(scene, base)
    check_result(more, absorbing)
    if scene["estimator"] == "forward":
        t, se = transmitted(base, scene["photons"])
        t2, se2 = transmitted(absorbing, scene["photons"])
        assert t2 - t <= N_SIGMA * (se + se2), (t, se, t2, se2)
        event("T fell by more than 4 sigma" if t - t2 > N_SIGMA * (se + se2) else "T within 4 sigma")
        assert absorbing.ledger["absorbed"] >= base.ledger["absorbed"] - N_SIGMA * (
            base.ledger_stderr["absorbed"] + absorbing.ledger_stderr["absorbed"])
    for name, d in base.detectors.items():
        d2 = absorbing.detectors[name]
        assert d2.total - d.total <= N_SIGMA * (d.total_stderr + d2.total_stderr), (name, d.total, d2.total)


def mirror_x(scene: dict) -> dict:
    """The cuvette scene mirrored in the plane x = 0: the source enters through +x instead of -x, detectors on -x
    and +x swap, and x coordinates (in-plane on the +-y and +-z faces) and x direction components change sign."""
    m = copy.deepcopy(scene)
    src = m["source"]
    src["face"] = "+x"
    if "direction" in src:
        src["direction"] = [-src["direction"][0], *src["direction"][1:]]
    for det in m["detectors"]:
        det["face"] = {"-x": "+x", "+x": "-x"}.get(det["face"], det["face"])
        if "centre_cm" in det and det["face"][1] != "x":
            det["centre_cm"] = [-det["centre_cm"][0], det["centre_cm"][1]]  # x is the first in-plane coordinate
    m["seed"] = scene["seed"] + 1  # an independent run: the two estimates' errors add in quadrature
    return m


@settings(max_examples=80, **SETTINGS)
@given(scene=scenes(kind="cuvette", source_face="-x"))
def test_mirrored_cuvette_gives_the_mirrored_result(scene):
    """Every ledger entry, detector signal and fluorophore tally of the mirrored scene (independent seed) agrees
    with the original within 4 combined standard errors (pooled binomial error for the forward estimator's
    fractions, so that a count of 0 on one side is not taken as exact)."""
    if validate(scene) is None:
        return
    mirrored = mirror_x(scene)
    a, b = run(scene), run(mirrored)
    check_result(scene, a)
    check_result(mirrored, b)
    sa, sb = signals(a), signals(b)
    event("a detector sees light" if any(d.total > 0 for d in a.detectors.values()) else "no detected light")
    n = scene["photons"]
    for key, (x, ex) in sa.items():
        y, ey = sb[key]
        # (on the weighted elastic kernel a packet adds w in [0, 1]: its variance is at most the binomial one)
        binomial = scene["estimator"] == "forward" and not key.endswith(("absorbed", "emitted", "roulette"))
        if binomial:  # two binomial fractions of n photons each: the pooled error under "equal"
            p = 0.5 * (x + y)
            sigma = math.sqrt(max(p * (1.0 - p), 0.0) * 2.0 / n)
        else:
            sigma = math.hypot(ex, ey)
        assert abs(x - y) <= N_SIGMA * sigma + 1e-12, (key, x, ex, y, ey)


@settings(max_examples=80, **SETTINGS)
@given(scene=scenes(scattering=True, spectral_coefficients=False),
       g_small=st.one_of(st.sampled_from([1e-6, -1e-6]), log_uniform(1e-9, 1e-5).flatmap(
           lambda g: st.sampled_from([g, -g]))))
def test_g_to_zero_meets_g_zero(scene, g_small):
    """g = +-1e-9 .. 1e-5 (either side of the sampler's isotropic threshold 1e-6) against g = 0, same seed: the
    results are identical, or agree within 4 (se + se') (a bound valid for correlated estimates)."""
    scene["medium"]["anisotropy"] = 0.0
    if validate(scene) is None:
        return
    near = copy.deepcopy(scene)
    near["medium"]["anisotropy"] = g_small
    a, b = run(scene), run(near)
    check_result(scene, a)
    check_result(near, b)
    sb = signals(b)
    identical = 0
    for key, (x, ex) in signals(a).items():
        y, ey = sb[key]
        identical += x == y
        assert abs(x - y) <= N_SIGMA * (ex + ey) + 1e-12, (key, x, ex, y, ey)
    event("identical" if identical == len(sb) else "within 4 sigma")


# ====================================================================================================== found here
# Relative spectra are "any scale", up to 1e300 a value; where their area (or a power spectrum's photon flux,
# power x wavelength) overflowed double precision, validation accepted the scene (or called it "zero area") and
# lowering gave NaN or a fallback distribution: all light silently sampled in one bin. Validation now refuses them.
_GRID_FAR_IR = {"start_nm": 50_000.0, "stop_nm": 60_000.0, "step_nm": 5000.0}
_DYE_AT = {"name": "d", "concentration_M": 1e-4, "quantum_yield": 1.0,
           "extinction": {"wavelength_nm": [400.0, 600.0], "per_M_per_cm": [1e4, 1e4]}}


def _overflow_scene(source: dict, emission: dict | None = None, grid: dict | None = None) -> dict:
    return {"geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.0], "n_medium": 1.33},
            "medium": {"fluorophores": [{**_DYE_AT, "emission": emission}] if emission else []},
            "source": source, "detectors": [{"name": "back", "face": "+x"}],
            "spectral_grid": grid or {"start_nm": 500.0, "stop_nm": 600.0, "step_nm": 10.0}, "photons": 1000}


OVERFLOWING = {
    # photon flux 1e300 x 5e4 nm x 1e4 nm: inf (the source CDF was [nan, nan, 1]: every photon in the last bin)
    "power source spectrum in the far infrared": _overflow_scene(
        {"kind": "pencil", "spectrum": {"wavelength_nm": [50_000.0, 60_000.0], "values": [1e300, 1e300],
                                        "quantity": "power"}}, grid=_GRID_FAR_IR),
    # slope 1e300 / 1e-9 nm = inf (the emission CDF fell back to all 1: every fluorescence photon in bin 0)
    "emission rising within 1e-9 nm": _overflow_scene(
        {"kind": "pencil", "wavelength_nm": 500.0},
        {"wavelength_nm": [540.0, 540.000000001, 560.0], "relative": [0.0, 1e300, 1e300]}),
    # slope -inf: the area was -inf and the error said "the spectrum has zero area"
    "emission falling within 1e-9 nm": _overflow_scene(
        {"kind": "pencil", "wavelength_nm": 500.0},
        {"wavelength_nm": [540.0, 550.0, 550.000000001], "relative": [0.0, 1e300, 0.0]}),
}


@pytest.mark.parametrize("name", sorted(OVERFLOWING))
def test_spectrum_whose_area_overflows_is_refused_clearly(name):
    with pytest.raises(ValueError, match="overflows double precision.*rescale"):
        Scene.model_validate(OVERFLOWING[name])


def test_spectrum_at_1e300_that_does_not_overflow_is_sampled_as_at_scale_1():
    """The refusal is only where the arithmetic overflows: "any scale" still holds below that."""
    emission = {"wavelength_nm": [540.0, 550.0, 560.0], "relative": [0.0, 1e300, 0.0]}
    big = lower_scene(Scene.model_validate(_overflow_scene({"kind": "pencil", "wavelength_nm": 500.0}, emission)))
    emission["relative"] = [0.0, 1.0, 0.0]
    one = lower_scene(Scene.model_validate(_overflow_scene({"kind": "pencil", "wavelength_nm": 500.0}, emission)))
    np.testing.assert_allclose(big.emission_cdf, one.emission_cdf, rtol=1e-12)
    source = {"kind": "pencil", "spectrum": {"wavelength_nm": [50_000.0, 60_000.0], "values": [1e290, 1e290],
                                             "quantity": "power"}}
    ki = lower_scene(Scene.model_validate(_overflow_scene(source, grid=_GRID_FAR_IR)))
    assert np.all(np.isfinite(ki.source_cdf)) and ki.source_cdf[-1] == 1.0
