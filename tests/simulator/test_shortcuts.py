"""The planner's kernel shortcut (issue 7, item 2): the weighted elastic kernel against the full analog model, and
its exact Beer-Lambert flights in clear media. The planner runs it on its own in clear media; the scattering
scenes here force it (``elastic_kernel: "weighted"``), which is how a user asks for it there.

Every comparison runs the analog kernel (``shortcuts: false``) and the weighted elastic kernel on the same scene
with different seeds (independent estimates) and asks |weighted - analog| < 4 sqrt(se_w^2 + se_a^2) for each
ledger entry, each detector's band total and each spectral bin holding at least 1% of a detector's signal.
References that nobody here wrote: van de Hulst (1980) as tabulated in the MCML manual (Wang, Jacques & Zheng
1995): R_d = 0.09739, T = 0.66096 for mu_a 10, mu_s 90 cm^-1, g 0.75, d 0.02 cm, n 1 (5 decimals: bound 5e-6);
Beer-Lambert T = exp(-mu_a d) for a clear index-matched slab (no reflection anywhere: Fresnel R = 0 at n1 = n2).
"""

import copy
import math

import numpy as np
import pytest

from simulator import simulate

N_SIGMA = 4.0
KEYS = ("R_specular", "R_diffuse", "T_unscattered", "T_diffuse", "escaped_other", "absorbed", "truncated")

MCML = {"geometry": {"kind": "slab", "thickness_cm": 0.02, "n_medium": 1.0},
        "medium": {"absorption_per_cm": 10.0, "scattering_per_cm": 90.0, "anisotropy": 0.75},
        "source": {"kind": "pencil", "wavelength_nm": 500.0},
        "detectors": [{"name": "R", "face": "top"}, {"name": "T", "face": "bottom"}],
        "spectral_grid": {"start_nm": 500, "stop_nm": 500, "step_nm": 1}, "chunk_photons": 4096}

LAMP = {"kind": "pencil", "spectrum": {"wavelength_nm": [450.0, 550.0, 650.0], "values": [0.5, 1.0, 0.3]}}
WEIGHTED = {"elastic_kernel": "weighted"}
SCENES = {
    "mcml_slab": {**MCML, **WEIGHTED},
    "slab_with_slides_oblique_beam": {
        "geometry": {"kind": "slab", "thickness_cm": 0.1, "n_medium": 1.4, "n_below": 1.2,
                     "slides": {"thickness_cm": 0.1, "n": 1.52}},
        "medium": {"absorption_per_cm": 2.0, "scattering_per_cm": 60.0, "anisotropy": -0.3},
        "source": {"kind": "beam", "radius_cm": 0.05, "wavelength_nm": 500.0, "direction": [0.3, 0.0, 1.0]},
        "detectors": [{"name": "top", "face": "top"}, {"name": "small", "face": "bottom", "aperture_radius_cm": 0.2,
                                                       "acceptance_half_angle_deg": 30.0}],
        "spectral_grid": {"start_nm": 500, "stop_nm": 500, "step_nm": 1}, "chunk_photons": 4096, **WEIGHTED},
    # a glass cuvette of a turbid, coloured liquid lit by a lamp: wavelength-dependent absorption and scattering,
    # a non-emitting dye (quantum yield 0) whose absorbed share is tallied
    "cuvette_lamp_dye_qy0": {
        "geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.0], "wall_thickness_cm": 0.1,
                     "n_wall": 1.5, "n_medium": 1.33},
        "medium": {"absorption_per_cm": {"wavelength_nm": [400.0, 700.0], "values": [0.2, 1.5]},
                   "scattering_per_cm": {"at_500nm_per_cm": 8.0, "power": 1.2},
                   "anisotropy": 0.7,
                   "fluorophores": [{"name": "dark", "concentration_M": 2e-5, "quantum_yield": 0.0,
                                     "extinction": {"wavelength_nm": [400.0, 550.0, 700.0],
                                                    "per_M_per_cm": [1e3, 3e4, 1e3]},
                                     "emission": {"wavelength_nm": [560.0, 600.0, 640.0],
                                                  "relative": [0.0, 1.0, 0.0]}}]},
        "source": LAMP,
        "detectors": [{"name": "side", "face": "+y"}, {"name": "through", "face": "+x", "aperture_radius_cm": 0.3},
                      {"name": "back", "face": "-x", "acceptance_half_angle_deg": 45.0}],
        "spectral_grid": {"start_nm": 450, "stop_nm": 650, "step_nm": 20}, "chunk_photons": 4096, **WEIGHTED},
    # clear: exact Beer-Lambert flights on the weighted kernel (the planner's own choice); Fresnel at four
    # interfaces, guided light in the walls
    "clear_cuvette_lamp": {
        "geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.0], "wall_thickness_cm": 0.1,
                     "n_wall": 1.5, "n_medium": 1.33},
        "medium": {"absorption_per_cm": {"wavelength_nm": [400.0, 700.0], "values": [0.5, 3.0]}},
        "source": {**LAMP, "kind": "beam", "radius_cm": 0.2, "direction": [1.0, 0.1, 0.0]},
        "detectors": [{"name": "through", "face": "+x"}, {"name": "back", "face": "-x"},
                      {"name": "side", "face": "+y"}],
        "spectral_grid": {"start_nm": 450, "stop_nm": 650, "step_nm": 20}, "chunk_photons": 4096},
}


def _agree(a, sa, b, sb, what):
    sigma = math.hypot(sa, sb)
    assert abs(a - b) <= N_SIGMA * sigma + 1e-15, f"{what}: analog {a:.6g} +- {sa:.2g}, weighted {b:.6g} +- {sb:.2g}"


@pytest.mark.parametrize("name", sorted(SCENES))
def test_weighted_elastic_kernel_meets_the_analog_model(name):
    scene = SCENES[name]
    full = simulate({**scene, "shortcuts": False}, photons=100_000, seed=11)
    fast = simulate(scene, photons=100_000, seed=12)
    assert full.plan.kernel == "analog" and fast.plan.kernel == "weighted"
    for k in KEYS:
        _agree(full.ledger[k], full.ledger_stderr[k], fast.ledger[k], fast.ledger_stderr[k], f"ledger {k}")
        _agree(full.energy_ledger[k], full.energy_ledger_stderr[k], fast.energy_ledger[k],
               fast.energy_ledger_stderr[k], f"energy ledger {k}")
    assert abs(fast.ledger["roulette"]) <= N_SIGMA * fast.ledger_stderr["roulette"] + 1e-15
    for det, a in full.detectors.items():
        b = fast.detectors[det]
        _agree(a.total, a.total_stderr, b.total, b.total_stderr, f"{det} total")
        pa, pb = np.asarray(a.photons_per_nm), np.asarray(b.photons_per_nm)
        for i in np.flatnonzero(pa >= 0.01 * pa.sum()):
            _agree(pa[i], a.photons_per_nm_stderr[i], pb[i], b.photons_per_nm_stderr[i], f"{det} bin {i}")
    for fl, a in full.fluorophores.items():
        b = fast.fluorophores[fl]
        _agree(a.absorbed, a.absorbed_stderr, b.absorbed, b.absorbed_stderr, f"{fl} absorbed")
        assert a.emitted == b.emitted == 0.0
    assert fast.checks is not None and all(c.passed for c in fast.checks.energy)


def test_weighted_kernel_meets_van_de_hulst():
    r = simulate({**MCML, **WEIGHTED}, photons=200_000, seed=3)
    assert r.plan.kernel == "weighted"
    for det, ref in (("R", 0.09739), ("T", 0.66096)):
        d = r.detectors[det]
        assert abs(d.total - ref) <= N_SIGMA * d.total_stderr + 5e-6, (det, d.total, d.total_stderr, ref)


@pytest.mark.parametrize("mu_a_d", [1e-6, 1.0, 50.0, 700.0])
def test_clear_index_matched_slab_is_exact_beer_lambert(mu_a_d):
    """No scattering and n = 1 everywhere: every packet flies straight through with weight exp(-mu_a d): the result
    is exact, even where the analog kernel would see no photon (T = 1e-304 at 700), and its standard error is zero
    up to the rounding of the sum-of-squares formula (about sqrt(machine epsilon) of the value)."""
    d = 0.5
    scene = {"geometry": {"kind": "slab", "thickness_cm": d, "n_medium": 1.0},
             "medium": {"absorption_per_cm": mu_a_d / d}, "source": {"kind": "pencil", "wavelength_nm": 500.0},
             "detectors": [{"name": "T", "face": "bottom"}],
             "spectral_grid": {"start_nm": 500, "stop_nm": 500, "step_nm": 1}, "photons": 1000}
    r = simulate(scene)
    expected = math.exp(-mu_a_d)
    assert r.plan.kernel == "weighted"
    rounding = 2 * math.sqrt(np.finfo(float).eps)
    assert r.detectors["T"].total == pytest.approx(expected, rel=1e-12)
    assert r.detectors["T"].total_stderr <= rounding * expected
    assert r.ledger["T_unscattered"] == pytest.approx(expected, rel=1e-12)
    assert r.ledger["absorbed"] == pytest.approx(-math.expm1(-mu_a_d), rel=1e-9)
    assert r.ledger_stderr["absorbed"] <= rounding


def test_clear_slab_in_air_beats_the_analog_error_by_far():
    """n = 1.5 in air, mu_a d = 0.5: only the Fresnel choices are random on the weighted kernel. Reference: the
    incoherent multiple-reflection series (Born & Wolf section 1.5; R = ((n-1)/(n+1))^2 at normal incidence),
    T_total = (1-R)^2 T / (1 - R^2 T^2) with T = exp(-mu_a d)."""
    n, mu_a, d = 1.5, 5.0, 0.1
    scene = {"geometry": {"kind": "slab", "thickness_cm": d, "n_medium": n}, "medium": {"absorption_per_cm": mu_a},
             "source": {"kind": "pencil", "wavelength_nm": 500.0}, "detectors": [{"name": "T", "face": "bottom"}],
             "spectral_grid": {"start_nm": 500, "stop_nm": 500, "step_nm": 1}, "photons": 20_000, "seed": 2}
    fast, full = simulate(scene), simulate({**scene, "shortcuts": False})
    r, t = ((n - 1) / (n + 1)) ** 2, math.exp(-mu_a * d)
    expected = (1 - r) ** 2 * t / (1 - r * r * t * t)
    for res in (fast, full):
        d_ = res.detectors["T"]
        assert abs(d_.total - expected) <= N_SIGMA * d_.total_stderr + 1e-12
    # the analog error is binomial, sqrt(p (1 - p) / N); the weighted one comes from the 4% Fresnel reflections only:
    # a packet adds T (1-R)^2 (probability ~0.92) or ~0, variance ~0.027 against 0.247: errors ~3x smaller
    assert fast.detectors["T"].total_stderr < full.detectors["T"].total_stderr / 2.5


def test_roulette_is_unbiased_where_it_plays_often():
    """A thick, strongly absorbing slab (albedo 0.5, tau 20): most packets end in roulette; its ledger entry is zero
    within its error, and the result meets the analog one."""
    scene = {"geometry": {"kind": "slab", "thickness_cm": 1.0, "n_medium": 1.4},
             "medium": {"absorption_per_cm": 10.0, "scattering_per_cm": 10.0, "anisotropy": 0.0},
             "source": {"kind": "pencil", "wavelength_nm": 500.0},
             "detectors": [{"name": "R", "face": "top"}],
             "spectral_grid": {"start_nm": 500, "stop_nm": 500, "step_nm": 1}, "chunk_photons": 4096}
    fast = simulate({**scene, **WEIGHTED}, photons=100_000, seed=5)
    full = simulate(scene, photons=100_000, seed=6)
    assert full.plan.kernel == "analog"  # the planner's choice in a scattering medium
    assert fast.work["roulette_ends_per_photon"] > 0.5
    # and ends them: in an infinite medium of albedo-equivalent mu_a = mu_s a packet needs ~9.2 flights to fall
    # below 1e-4 (E[log w] = -mu_a / mu_s per flight) and ~10.5 with the roulette survivors (a 2e4-packet
    # simulation of that rule alone); escapes only shorten it
    assert fast.work["scatterings_per_photon"] < 12.0
    assert abs(fast.ledger["roulette"]) <= N_SIGMA * fast.ledger_stderr["roulette"]
    assert fast.ledger_stderr["roulette"] > 0
    _agree(full.detectors["R"].total, full.detectors["R"].total_stderr, fast.detectors["R"].total,
           fast.detectors["R"].total_stderr, "R")


def test_weighted_kernel_is_bit_identical_at_any_thread_count():
    scene = SCENES["cuvette_lamp_dye_qy0"]
    a = simulate(scene, photons=30_000, seed=9, threads=1)
    b = simulate(scene, photons=30_000, seed=9, threads=2)
    assert a.detectors == b.detectors and a.ledger == b.ledger and a.fluorophores == b.fluorophores


def test_plan_reports_the_kernel_and_why():
    def reason(r):
        return {i.effect: i for i in r.plan.items}["weighted elastic kernel"].reason

    cam = copy.deepcopy({**MCML, **WEIGHTED})
    cam["detectors"].append({"kind": "camera", "name": "cam", "position_cm": [0.0, 0.0, -3.0],
                             "look_at_cm": [0.0, 0.0, 0.0], "pixels": [8, 8], "fov_deg": 30.0})
    r = simulate(cam, photons=2000)
    assert r.plan.kernel == "analog" and "camera" in reason(r)
    r = simulate({**MCML, **WEIGHTED, "shortcuts": False}, photons=2000)
    assert r.plan.kernel == "analog" and "shortcuts is false" in reason(r)
    r = simulate(MCML, photons=2000)  # auto, scattering: analog, and the plan says why
    assert r.plan.kernel == "analog" and "the medium scatters" in reason(r) and r.ledger["roulette"] == 0.0
    r = simulate({**MCML, **WEIGHTED}, photons=2000)
    assert r.plan.kernel == "weighted" and any("weighted elastic" in s for s in r.plan.shortcuts)
    clear = {**MCML, "medium": {"absorption_per_cm": 10.0}}
    r = simulate(clear, photons=2000)
    assert r.plan.kernel == "weighted" and "nothing fluoresces" in r.plan.shortcuts[0]
    r = simulate({**clear, "elastic_kernel": "analog"}, photons=2000)
    assert r.plan.kernel == "analog" and "the scene's choice" in reason(r)
    # fluorescence needs the analog kernel whatever elastic_kernel says
    dye = {"name": "dye", "concentration_M": 1e-5, "quantum_yield": 0.5,
           "extinction": {"wavelength_nm": [400.0, 600.0], "per_M_per_cm": [1e4, 1e4]},
           "emission": {"wavelength_nm": [500.0, 550.0, 600.0], "relative": [0.0, 1.0, 0.0]}}
    r = simulate({**clear, **WEIGHTED, "medium": {"fluorophores": [dye]},
                  "spectral_grid": {"start_nm": 450, "stop_nm": 600, "step_nm": 10}}, photons=2000)
    assert r.plan.kernel == "analog"
