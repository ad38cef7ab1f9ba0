"""The scene model reads and writes JSON without loss, and the examples validate."""

import json
from pathlib import Path

import pytest

from simulator import Scene, load_scene
from simulator.api import scene_sha256

EXAMPLES = sorted((Path(__file__).resolve().parents[2] / "examples").glob("*.json"))


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_example_round_trips_through_json(path):
    scene = load_scene(path)
    text = scene.model_dump_json()
    again = Scene.model_validate_json(text)
    assert again == scene
    assert scene_sha256(again) == scene_sha256(scene)
    # the written JSON names every default explicitly, so it is a complete record of the run
    data = json.loads(text)
    assert {"photons", "seed", "spectral_grid", "chunk_photons", "max_fluorescence_events"} <= set(data)


def test_there_are_three_examples():
    names = {p.name for p in EXAMPLES}
    assert {"mcml_slab.json", "fluorescein_cuvette.json", "egfp_scattering_cuvette.json"} <= names


def test_direction_is_normalised_once():
    scene = Scene.model_validate({
        "geometry": {"kind": "slab", "thickness_cm": 1.0, "n_medium": 1.33},
        "source": {"kind": "pencil", "wavelength_nm": 500.0, "direction": [0.0, 0.0, 2.0]},
        "spectral_grid": {"start_nm": 500, "stop_nm": 500, "step_nm": 1},
    })
    assert scene.source.direction == (0.0, 0.0, 1.0)
    assert Scene.model_validate_json(scene.model_dump_json()).source.direction == (0.0, 0.0, 1.0)


def test_points_on_faces_may_be_given_by_their_in_plane_coordinates():
    base = {"geometry": {"kind": "cuvette", "inner_size_cm": [1.0, 2.0, 3.0], "wall_thickness_cm": 0.1,
                         "n_medium": 1.33},
            "source": {"kind": "pencil", "wavelength_nm": 500.0, "position_cm": [0.1, 0.2]},
            "detectors": [{"name": "side", "face": "+y", "centre_cm": [0.3, -0.4]}]}
    scene = Scene.model_validate(base)
    # "-x" face: its outer plane is x = -(1/2 + 0.1); the in-plane axes are y, z
    assert scene.source.position_cm == (-0.6, 0.1, 0.2)
    # "+y" face: y = 2/2 + 0.1; in-plane axes x, z
    assert scene.detectors[0].centre_cm == (0.3, 1.1, -0.4)
    three_d = {**base, "source": {**base["source"], "position_cm": [-0.6, 0.1, 0.2]},
               "detectors": [{"name": "side", "face": "+y", "centre_cm": [0.3, 1.1, -0.4]}]}
    assert Scene.model_validate(three_d) == scene
    with pytest.raises(ValueError, match="outside face"):
        Scene.model_validate({**base, "source": {**base["source"], "position_cm": [1.5, 0.0]}})
