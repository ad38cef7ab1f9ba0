"""``fluorosim reproduce abdellah2017``: runs end to end (tiny photon counts), writes the documented files and keys,
and refuses bad options with exit status 2."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from simulator.api import load_scene
from simulator.cli import app
from simulator.reproduce import abdellah2017 as A

SUMMARY_KEYS = {"paper", "quality", "estimator", "wall_time_s", "cpu_time_s", "load_average", "machine", "setup",
                "scattering", "extinction_tails", "energy_test", "spectral_agreement", "figure2", "cases", "warnings"}
CASE_KEYS = {"dye", "label", "concentration_M", "excitation_nm", "absorbance_at_excitation_per_cm", "photons", "seed",
             "elapsed_s", "scene_sha256", "ledger", "energy_ledger", "energy_checks", "energy_passed",
             "fluorescence_emitted_per_photon", "detectors", "warnings", "camera"}
AGREEMENT_KEYS = {"counts", "spectral_angle_deg", "spectral_angle_deg_stderr", "spectral_angle_noise_floor_deg",
                  "peak_shift_nm", "peak_shift_nm_stderr", "centroid_shift_nm", "centroid_shift_nm_stderr",
                  "expected_centroid_shift_nm"}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("abdellah2017")
    result = CliRunner().invoke(app, ["reproduce", "abdellah2017", "--out", str(out), "--test-quality",
                                      "--threads", "1"])
    return out, result


def test_writes_the_four_files(run):
    out, result = run
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.iterdir()) == ["figure2.png", "figure3.png", "report.md", "summary.json"]
    fig2, fig3 = Image.open(out / "figure2.png"), Image.open(out / "figure3.png")
    assert fig2.size[0] > 300 and fig2.size[1] > 600 and fig3.size[0] > 600
    report = (out / "report.md").read_text()
    for heading in ("## Setup", "## Energy test", "## Spectral agreement", "### EGFP", "### mCherry", "## Figures"):
        assert heading in report
    assert "exposure" in report and "k = " in report


def test_summary_has_the_documented_keys(run):
    out, _ = run
    s = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= s.keys()
    assert s["quality"]["name"] == "test" and s["estimator"] == A.DEFAULT_ESTIMATOR == "light_tracing"
    assert s["cpu_time_s"] > 0 and len(s["load_average"]) == 2
    assert len(s["cases"]) == len(A.DYES) * len(A.CONCENTRATIONS_M)
    for c in s["cases"]:
        assert CASE_KEYS <= c.keys()
        assert set(c["detectors"]) == {"side", "side_face", "front"}
        for d in c["detectors"].values():
            assert {"total", "fluorescence_total", "spectral_agreement", "effective_path_length"} <= d.keys()
            if d["spectral_agreement"] is not None:
                assert AGREEMENT_KEYS <= d["spectral_agreement"].keys()
    assert s["energy_test"]["passed"] is True and s["energy_test"]["checks"] > 0
    assert set(s["spectral_agreement"]) == set(A.DYES)
    assert [r["concentration_M"] for r in s["figure2"]["rows"]] == [0.06, A.RENDER_DILUTE_M, A.RENDER_DILUTE_M]
    assert all(r["exposure_factor"] > 0 for r in s["figure2"]["rows"])
    # the excitation lines and the dyes by id
    assert {(c["dye"], c["excitation_nm"]) for c in s["cases"]} == {("egfp", 460.0), ("mcherry", 520.0)}


@pytest.mark.parametrize(("args", "message"), [
    (["reproduce", "abdellah2017", "--quality", "fast"], "--quality must be one of quick, standard, reference"),
    (["reproduce", "abdellah2016"], "unknown experiment 'abdellah2016'"),
    (["reproduce", "abdellah2017", "--estimator", "magic"], "--estimator must be one of"),
    (["reproduce", "abdellah2017", "--threads", "0"], "--threads must be between 1"),
])
def test_bad_options_exit_2(tmp_path, args, message):
    result = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "x")])
    assert result.exit_code == 2, result.output
    assert message in result.output and "Traceback" not in result.output
    assert not (tmp_path / "x").exists()


def test_scenes_validate_and_use_the_database_records():
    cases = A.build_cases(A.TEST_QUALITY, estimator="forward")
    assert len({c.scene["seed"] for c in cases}) == len(cases)
    for c in cases:
        scene = load_scene(c.scene)
        f = scene.medium.fluorophores[0]
        assert f.dye == c.dye and f.concentration_M == c.concentration_M
        assert scene.source.wavelength_nm == A.DYES[c.dye]["excitation_nm"]
        assert [d.name for d in scene.face_detectors] == ["side", "side_face", "front"]
        assert len(scene.cameras) == 1
        assert {r["id"] for r in scene.records_used} == {c.dye, "water"}
    with pytest.raises(ValueError, match="estimator must be one of"):
        A.build_cases(A.TEST_QUALITY, estimator="magic")


def test_intralipid_numbers():
    m = A.intralipid()
    # van Staveren et al. 1991 (VTS): mu_s = VF 2.54e9 lambda^-2.4 mm^-1; VTS's test: 5.460981 mm^-1 at 600 nm, VF 0.01
    mus_600 = m["scattering_per_cm"]["at_500nm_per_cm"] * (600.0 / 500.0) ** -2.4
    assert math.isclose(mus_600, 54.60981, rel_tol=1e-6)
    g = dict(zip(m["anisotropy"]["wavelength_nm"], m["anisotropy"]["values"], strict=True))
    assert math.isclose(g[400.0], 1.1 - 5.8e-4 * 400.0) and math.isclose(g[800.0], 1.1 - 5.8e-4 * 800.0)


def test_mcherry_extinction_tail_is_continuous_and_decays():
    assert A.extinction_tail("egfp") is None  # EGFP's emission ends where its measured extinction does (700 nm)
    t = A.extinction_tail("mcherry")
    assert t["end_nm"] == 650.0 and 3.0 < t["tau_nm"] < 15.0
    e = np.asarray(t["per_M_per_cm"])
    assert np.all(np.diff(e) < 0) and e[0] < t["epsilon_end_per_M_per_cm"] < 1.2 * e[0]
    scene = load_scene(A.scene_for("mcherry", 0.06, 10, 0, pixels=None))
    mu = scene.medium.absorption_per_cm.at(np.array([600.0, 650.0, 660.0]))
    expected_660 = math.log(10.0) * 0.06 * t["epsilon_end_per_M_per_cm"] * math.exp(-10.0 / t["tau_nm"])
    assert mu[0] == 0.0 and mu[1] == 0.0 and math.isclose(mu[2], expected_660, rel_tol=1e-3)
    with pytest.raises(ValueError, match="max_fluorescence_events"):
        A.scene_for("mcherry", 0.06, 10, 0, pixels=None, max_fluorescence_events=None)


def test_effective_path_length_recovers_a_beer_lambert_ratio():
    rng = np.random.default_rng(1)
    wl = np.arange(500.0, 600.0)
    emission = np.exp(-0.5 * ((wl - 540.0) / 15.0) ** 2)
    mu_a = 3.0 * np.exp(-(wl - 500.0) / 20.0)  # cm^-1, falling to the red
    detected = rng.poisson(2e5 * emission * np.exp(-mu_a * 0.7) / emission.sum())
    fit = A.effective_path_length(detected.astype(float), emission, mu_a)
    assert abs(fit["L_cm"] - 0.7) < 4.0 * fit["L_cm_stderr"] and fit["L_cm_stderr"] < 0.01
    assert A.effective_path_length(np.zeros_like(wl), emission, mu_a) is None


def test_light_tracing_renders_figure2(run):
    """The default (``--estimator light_tracing``): the Figure 2 scenes are light-traced with the camera and the
    scenery (camera paths shared among the bands by their CIE weight), the others forward without it; summary.json
    records each camera's estimator, median_relative_error_lit and the pixels it is over."""
    cases = A.build_cases(A.TEST_QUALITY)
    for case in cases:
        render = case.concentration_M in (A.MAIN_CONCENTRATION_M, A.RENDER_DILUTE_M)
        # the face detectors: a forward scene without the camera; Figure 2: a scene of its own, camera only
        assert case.scene["estimator"] == "forward"
        assert [d["name"] for d in case.scene["detectors"]] == ["side", "side_face", "front"]
        assert (case.render is not None) == render
        if render:
            assert case.render["estimator"] == "light_tracing"
            assert [d.get("kind") for d in case.render["detectors"]] == ["camera"]
            assert case.render["scenery"]["band_allocation"] == "cie"
            assert case.render["chunk_photons"] == A.light_tracing_chunk_photons(case.render["photons"])
            assert case.render["seed"] == case.scene["seed"] + A.RENDER_SEED_OFFSET
            assert (case.render["photons"], case.render["scenery"]["samples_per_pixel"]) == A.render_budget(
                A.TEST_QUALITY, case.dye, case.concentration_M)
    out, result = run
    assert result.exit_code == 0, result.output
    s = json.loads((out / "summary.json").read_text())
    cams = [c["camera"] for c in s["cases"] if c["camera"] is not None]
    assert len(cams) == 2 * len(A.DYES) and all(c["estimator"] == "light_tracing" for c in cams)
    for c in s["cases"]:
        assert (c["render"] is not None) == (c["camera"] is not None)
        if c["render"] is not None:
            assert c["render"]["estimator"] == "light_tracing" and c["camera"]["photons"] == c["render"]["photons"]
            # the Figure 2 scene's own checks are the case's too (its camera's energy bound among them)
            names = [e["name"] for e in c["energy_checks"]]
            assert A.RENDER_CHECK_PREFIX + "camera 'camera': detected energy <= emitted energy" in names
            assert "photon ledger closes" in names and A.RENDER_CHECK_PREFIX + "photon ledger closes" in names
    assert all(c["median_relative_error_lit"] is not None and c["median_relative_error_lit"] > 0 for c in cams)
    assert all(0 < c["lit_pixels"] <= c["pixels"][0] * c["pixels"][1] for c in cams)
    assert all(c["long_side_pixels"] == max(A.TEST_QUALITY.pixels) for c in cams)
    assert len(s["figure2"]["rows"]) == 3 and "note" not in s["figure2"]
    assert all(set(r["median_relative_error_lit"]) == set(A.DYES) for r in s["figure2"]["rows"])


def test_render_budgets():
    """The standard quality sizes each Figure 2 image's light-traced photons and scenery paths (all four images);
    a quality without budgets takes a tenth of the case's photons and its samples_per_pixel."""
    std = A.QUALITIES["standard"]
    assert std.render is not None
    assert set(std.render) == {(d, c) for d in A.DYES for c in (A.MAIN_CONCENTRATION_M, A.RENDER_DILUTE_M)}
    for (dye, c), (photons, spp) in std.render.items():
        assert A.render_budget(std, dye, c) == (photons, spp)
        assert photons >= A.LIGHT_TRACING_CHUNKS * A.LIGHT_TRACING_CHUNK_PHOTONS and 2 <= spp
    quick = A.QUALITIES["quick"]
    assert A.render_budget(quick, "egfp", 0.06) == (1_000_000, quick.samples_per_pixel)
    assert A.render_budget(quick, "egfp", 6e-5) == (100_000, quick.samples_per_pixel)
    assert A.render_budget(A.TEST_QUALITY, "egfp", 0.06) == (2 * A.LIGHT_TRACING_CHUNK_PHOTONS, 2)


def test_lanes_give_the_results_of_one_lane():
    """Two scenes at a time (``run_cases``' lanes) change nothing: every result is the one lane's, bit for bit."""
    cases = A.build_cases(A.TEST_QUALITY, concentrations=(A.MAIN_CONCENTRATION_M, 6e-3))[:2]
    one = A.run_cases(cases, threads=1, lanes=1)
    two = A.run_cases(cases, threads=1, lanes=2)
    for a, b in zip(one, two, strict=True):
        assert a.result.reproducible_json() == b.result.reproducible_json()
        assert (a.render is None) == (b.render is None)
        if a.render is not None:
            assert a.render.reproducible_json() == b.render.reproducible_json()
            assert np.array_equal(a.render.cameras["camera"].xyz, b.render.cameras["camera"].xyz)


def test_light_tracing_chunks():
    # 32 chunks at standard (1e6 light-traced photons per image), never under 4 096 photons
    assert A.LIGHT_TRACING_CHUNKS == 32
    assert A.light_tracing_chunk_photons(1_000_000) == 31_250
    assert A.light_tracing_chunk_photons(10_000_000) == 312_500
    assert A.light_tracing_chunk_photons(100_000) == A.LIGHT_TRACING_CHUNK_PHOTONS
    assert -(-10_000_000 // A.light_tracing_chunk_photons(10_000_000)) == A.LIGHT_TRACING_CHUNKS


def test_forward_renders_figure2(tmp_path):
    """``--estimator forward``: every scene forward, the Figure 2 scenes with the camera and the scenery."""
    result = CliRunner().invoke(app, ["reproduce", "abdellah2017", "--out", str(tmp_path), "--test-quality",
                                      "--threads", "1", "--estimator", "forward"])
    assert result.exit_code == 0, result.output
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["estimator"] == "forward"
    cams = [c["camera"] for c in s["cases"] if c["camera"] is not None]
    assert len(cams) == len(A.DYES) * len(A.CONCENTRATIONS_M) and all(c["estimator"] == "forward" for c in cams)
    assert all(c["median_relative_error_lit"] is not None and c["median_relative_error_lit"] > 0 for c in cams)
