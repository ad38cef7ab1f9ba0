"""One flattening of validation errors (``simulator.errors.flatten_validation_errors``): a bad scene reads the
same on the command line (``fluorosim simulate``: exit 2, one line per problem) and in the service's 422 body
(one ``{"field", "message"}`` per problem), union tags left out of the field paths."""

from __future__ import annotations

import json

from service_support import SMALL_SCENE, make_settings, scene, started
from typer.testing import CliRunner

from simulator import errors
from simulator import scene as scene_module
from simulator.cli import app

BAD = scene(SMALL_SCENE, photons=0, medium={
    "scattering_per_cm": {"wavelength_nm": [400.0, 600.0], "per_cm": [1.0, -2.0]},  # the "spectrum" union member
    "absorption_per_cm": 2.0, "anisotropy": 1.5})


def test_the_scene_union_tags_are_the_ones_dropped_from_error_paths():
    assert tuple(scene_module.UNION_TAGS) == errors.UNION_TAGS
    assert errors.LOCATION_TAGS == {"slab", "cuvette", *errors.UNION_TAGS}


def test_a_bad_scene_reads_the_same_on_the_command_line_and_over_http(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(BAD))
    res = CliRunner().invoke(app, ["simulate", str(path)])
    assert res.exit_code == 2
    cli_lines = [line.strip() for line in res.stderr.splitlines()[1:] if line.strip()]

    with started(make_settings(tmp_path)) as client:
        r = client.post("/simulations", json=BAD)
    assert r.status_code == 422
    http_lines = [f"{e['field']}: {e['message']}" for e in r.json()["errors"]]

    assert cli_lines == http_lines
    fields = [line.split(":", 1)[0] for line in http_lines]
    assert "photons" in fields and "medium.anisotropy" in fields
    assert any(f.startswith("medium.scattering_per_cm") for f in fields)
    assert not any(tag in f.split(".") for f in fields for tag in errors.LOCATION_TAGS)
    assert any(line.endswith("(got 1.5)") for line in http_lines)
