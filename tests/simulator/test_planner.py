"""The model planner (issue 7, item 2): the plan on scenes of different kinds, the reabsorption estimate
against the measured share of cascades, and the cascade shortcut against the full model."""

import copy

import pytest

from simulator import Scene, simulate
from simulator.lower import lower_scene
from simulator.planner import plan_scene

DYE = {"name": "dye", "concentration_M": 1e-5, "quantum_yield": 0.9,
       "extinction": {"wavelength_nm": [400.0, 480.0, 520.0, 560.0], "per_M_per_cm": [2e4, 8e4, 4e4, 0.0]},
       "emission": {"wavelength_nm": [490.0, 520.0, 600.0], "relative": [0.0, 1.0, 0.0]}}
CUVETTE = {"geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.0], "wall_thickness_cm": 0.1,
                        "n_wall": 1.5, "n_medium": 1.33},
           "medium": {"fluorophores": [DYE]}, "source": {"kind": "pencil", "wavelength_nm": 470.0},
           "detectors": [{"name": "side", "face": "+y"}, {"name": "front", "face": "-x"}],
           "spectral_grid": {"start_nm": 400, "stop_nm": 650, "step_nm": 5}, "chunk_photons": 4096}


def items(scene: dict) -> dict:
    s = Scene.model_validate(scene)
    plan, _ = plan_scene(s, lower_scene(s))
    return {i.effect: i for i in plan.items}


def test_plan_by_scene_kind():
    elastic = {"geometry": {"kind": "slab", "thickness_cm": 0.1, "n_medium": 1.0},
               "medium": {"scattering_per_cm": 10.0}, "source": {"kind": "pencil", "wavelength_nm": 500.0},
               "spectral_grid": {"start_nm": 500, "stop_nm": 500, "step_nm": 1}}
    it = items(elastic)
    assert not it["fluorescence"].modelled and "no fluorophores" in it["fluorescence"].reason
    assert it["scattering"].modelled
    assert not it["walls"].modelled
    assert not it["Fresnel reflection and refraction"].modelled  # n = 1 everywhere
    assert "reabsorption cascades" not in it
    it = items(CUVETTE)
    assert it["fluorescence"].modelled and it["walls"].modelled
    assert not it["scattering"].modelled and "samples the absorption point" in it["scattering"].reason
    clear = copy.deepcopy(CUVETTE)
    clear["medium"] = {"absorption_per_cm": 2.0}
    clear_items = items(clear)
    assert "exact Beer-Lambert" in clear_items["scattering"].reason and not clear_items["fluorescence"].modelled
    assert it["Fresnel reflection and refraction"].modelled
    assert it["reabsorption cascades"].modelled and "no target error" in it["reabsorption cascades"].reason
    off = copy.deepcopy(CUVETTE)
    off["source"]["wavelength_nm"] = 600.0  # the dye does not absorb there
    assert not items(off)["fluorescence"].modelled
    one = {**CUVETTE, "max_fluorescence_events": 1}
    assert not items(one)["reabsorption cascades"].modelled


@pytest.mark.parametrize("concentration_M", [1e-6, 1e-4])
def test_reabsorption_estimate_is_not_below_the_measured_share(concentration_M):
    sc = copy.deepcopy(CUVETTE)
    sc["medium"]["fluorophores"][0]["concentration_M"] = concentration_M
    full = simulate(sc, photons=200_000, seed=1)
    single = simulate({**sc, "max_fluorescence_events": 1}, photons=200_000, seed=1)
    estimate = {i.effect: i for i in full.plan.items}["reabsorption cascades"].reason
    share_estimate = float(estimate.split("share ")[1].split(" ")[0])
    for name, d in full.detectors.items():
        measured = 1 - single.detectors[name].fluorescence_total / d.fluorescence_total
        sigma = 2 * d.fluorescence_total_stderr / d.fluorescence_total  # the two runs share their seeds: bounded
        assert share_estimate >= measured - 4 * sigma, (name, share_estimate, measured, sigma)


def test_cascade_shortcut_is_taken_only_when_negligible_and_agrees_with_the_full_model():
    dilute = copy.deepcopy(CUVETTE)
    dilute["medium"]["fluorophores"][0]["concentration_M"] = 1e-8  # estimated share 0.008 < 0.25 x 0.05
    dilute["chunk_photons"] = 16384
    fast = simulate({**dilute, "target_relative_error": 0.05, "target": {"signal": "fluorescence"}}, seed=3)
    assert fast.stopping.reason == "target_reached"
    assert fast.plan.shortcuts == ["max_fluorescence_events: 1 (reabsorption cascades negligible)"]
    full = simulate(dilute, photons=fast.stopping.photons, seed=4)
    assert full.plan.shortcuts == []
    for name, d in fast.detectors.items():
        f = full.detectors[name]
        sigma = (d.fluorescence_total_stderr ** 2 + f.fluorescence_total_stderr ** 2) ** 0.5
        assert abs(d.fluorescence_total - f.fluorescence_total) < 4 * sigma, name
    concentrated = {**CUVETTE, "target_relative_error": 0.05}
    assert simulate(concentrated, seed=3).plan.shortcuts == []  # cascades matter here
