"""Water usable from 250 nm by default (issue 14): Segelstein 1981 below Pope & Fry 1997's first wavelength
(380 nm), Pope & Fry unchanged where it is measured; scenes within 380-727.5 nm resolve exactly as before."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from simulator.api import load_scene, scene_sha256, simulate

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "spectra_db" / "data"


def read(name: str) -> tuple[np.ndarray, np.ndarray]:
    with open(DATA / name) as fh:
        rows = list(csv.reader(line for line in fh if not line.startswith("#")))[1:]
    return np.array([float(a) for a, _ in rows]), np.array([float(b) for _, b in rows])


def water_scene(start: float, stop: float, line: float, **medium) -> dict:
    return {"geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 1.0]},
            "medium": {"solvent": "water", **medium},
            "source": {"kind": "pencil", "wavelength_nm": line},
            "detectors": [{"name": "side", "face": "+y"}],
            "spectral_grid": {"start_nm": start, "stop_nm": stop, "step_nm": 1.0}, "photons": 2000}


def test_water_from_250_nm_is_segelstein_below_380_and_pope_fry_above():
    scene = load_scene(water_scene(250.0, 500.0, 350.0))
    m = scene.medium
    assert m.solvent_absorption_variant == "pope_fry_1997+segelstein_1981"
    wl = scene.spectral_grid.centres_nm
    pf_w, pf_v = read("water_absorption_pope_fry_1997.csv")
    sg_w, sg_v = read("water_absorption_from_segelstein_1981_k.csv")
    got = m.solvent_absorption_per_cm.at(wl)
    above = wl >= pf_w[0]
    np.testing.assert_allclose(got[above], np.interp(wl[above], pf_w, pf_v), rtol=1e-12)
    last_below = sg_w[sg_w < pf_w[0]].max()
    below = wl <= last_below
    np.testing.assert_allclose(got[below], np.interp(wl[below], sg_w, sg_v), rtol=1e-12)
    entry = next(r for r in scene.records_used if r["field"] == "medium.solvent_absorption_per_cm")
    assert entry["variant"] == "pope_fry_1997+segelstein_1981" and entry["range_nm"][0] <= 250.0
    r = simulate(scene)
    assert not [w for w in r.warnings if "solvent_absorption" in w], r.warnings


def test_scenes_within_pope_fry_resolve_as_before():
    scene = load_scene(water_scene(400.0, 700.0, 488.0))
    assert scene.medium.solvent_absorption_variant == "pope_fry_1997"
    # examples/egfp_by_id.json: scene_sha256 measured at commit 36c9c27 (before this change), by
    # simulator.api.scene_sha256 on the scene resolved from the shipped catalog
    egfp = load_scene(json.loads((ROOT / "examples" / "egfp_by_id.json").read_text()))
    assert scene_sha256(egfp) == "0ac3cd41348aba76594257b1328d7bf8b9879d8bc90efb85f7ea9b723a5cce6f"


def test_named_variants_still_win():
    scene = load_scene(water_scene(300.0, 500.0, 350.0, solvent_absorption_variant="segelstein_1981"))
    assert scene.medium.solvent_absorption_variant == "segelstein_1981"
    scene = load_scene(water_scene(400.0, 500.0, 450.0,
                                   solvent_absorption_variant="pope_fry_1997+segelstein_1981"))
    assert scene.medium.solvent_absorption_variant == "pope_fry_1997+segelstein_1981"


def test_a_grid_starting_at_380_nm_keeps_the_default():
    """Its outer edge (379.5 nm) is not a wavelength the kernels evaluate: the scene resolves as before."""
    scene = load_scene(water_scene(380.0, 600.0, 450.0))
    assert scene.medium.solvent_absorption_variant == "pope_fry_1997"
    assert load_scene(water_scene(379.0, 600.0, 450.0)).medium.solvent_absorption_variant == (
        "pope_fry_1997+segelstein_1981")
