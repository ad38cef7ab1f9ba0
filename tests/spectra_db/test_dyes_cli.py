"""``fluorosim dyes list/show/import`` through the command line, on a database of its own."""

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from simulator.cli import app

DATA = Path(__file__).parents[2] / "spectra_db" / "data"
LIST_KEYS = {"id", "name", "kind", "extinction_peak_per_M_per_cm", "extinction_peak_nm", "quantum_yield",
             "excitation_max_nm", "emission_max_nm", "license"}


@pytest.fixture()
def cli(tmp_path, monkeypatch):
    from spectra_db.engine import dispose_all

    monkeypatch.setenv("FLUOROSIM_DATABASE_URL", f"sqlite:///{tmp_path / 'cli.db'}")
    dispose_all()
    runner = CliRunner()

    def run(*args):
        return runner.invoke(app, list(args))

    yield run
    dispose_all()


def test_list_json_has_the_shipped_records_with_the_documented_keys(cli):
    r = cli("dyes", "list", "--json")
    assert r.exit_code == 0, r.output
    records = {d["id"]: d for d in json.loads(r.stdout)}
    assert LIST_KEYS <= set(records["egfp"])
    # fluorophores.csv: egfp 55900 M^-1 cm^-1 at 488 nm, QY 0.60, licence CC BY-SA 4.0
    assert records["egfp"]["extinction_peak_per_M_per_cm"] == 55900
    assert records["egfp"]["quantum_yield"] == 0.60
    assert records["egfp"]["license"] == "CC BY-SA 4.0"
    assert records["cy5"]["missing"] == ["extinction_peak_per_M_per_cm", "quantum_yield"]
    table = cli("dyes", "list")
    assert table.exit_code == 0 and "egfp" in table.stdout and "rhodamine6g_ethanol" in table.stdout


def test_show_json_gives_the_molar_extinction_a_scene_uses(cli, tmp_path):
    r = cli("dyes", "show", "egfp", "--json", "--plot", str(tmp_path / "egfp.png"))
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    m = d["molar_extinction"]
    assert m["per_M_per_cm"][m["wavelength_nm"].index(488.0)] == pytest.approx(55900, rel=1e-12)
    assert {s["role"] for s in d["spectra"]} == {"excitation", "emission", "two_photon_excitation"}
    png = (tmp_path / "egfp.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_show_unknown_id_exits_2_and_lists_known_ids(cli):
    r = cli("dyes", "show", "no_such_dye")
    assert r.exit_code == 2
    assert "unknown id 'no_such_dye'" in r.output and "egfp" in r.output and "Traceback" not in r.output


def _import(cli, *extra, record_id="my_fluorescein"):
    return cli("dyes", "import", "--id", record_id, "--name", "My fluorescein",
               "--excitation", str(DATA / "fluorescein_0.1M_NaOH_pubspectra_excitation.csv"),
               "--excitation-kind", "relative", "--extinction-peak", "76900", "--extinction-peak-nm", "490",
               "--emission", str(DATA / "fluorescein_0.1M_NaOH_pubspectra_emission.csv"),
               "--quantum-yield", "0.93", "--origin", "test", "--license", "CC0", *extra)


def test_import_then_refuse_the_same_id_unless_a_new_version(cli):
    assert _import(cli).exit_code == 0
    again = _import(cli)
    assert again.exit_code == 2 and "exists" in again.output and "new version" in again.output
    v2 = _import(cli, "--new-version")
    assert v2.exit_code == 0 and "version 2" in v2.output
    shown = json.loads(cli("dyes", "show", "my_fluorescein", "--json", "--version", "1").stdout)
    assert shown["version"] == 1 and shown["extinction_peak_per_M_per_cm"] == 76900


@pytest.mark.parametrize(("content", "expected"), [
    ("wavelength_nm,value\n400,1\n401,nan\n", "not a finite number"),
    ("wavelength_nm,value\n400,1\n399,2\n", "strictly increase"),
    ("wavelength_nm,value\n400,1\n401,-2\n", "negative"),
    ("wavelength_nm,value\n150,1\n401,2\n", "outside 200-2500 nm"),
    ("400,1\n401,2\n402,3\n", "header"),
    ("# relative\nwavelength_nm,value\n400,1\n", "at least 2 data rows"),
])
def test_bad_import_files_exit_2_with_the_reason_and_store_nothing(cli, tmp_path, content, expected):
    bad = tmp_path / "bad.csv"
    bad.write_text(content)
    r = cli("dyes", "import", "--id", "bad_dye", "--name", "Bad", "--excitation", str(bad), "--excitation-kind",
            "relative", "--emission", str(DATA / "egfp_fpbase_emission.csv"), "--quantum-yield", "0.5")
    assert r.exit_code == 2, r.output
    assert expected in r.output and "Traceback" not in r.output
    assert cli("dyes", "show", "bad_dye").exit_code == 2  # nothing stored


def test_units_that_contradict_the_excitation_kind_are_refused(cli):
    # the PhotochemCAD file states M^-1 cm^-1 in its header; calling it relative is refused
    r = cli("dyes", "import", "--id", "r6g_wrong", "--name", "R6G", "--clip-negative",
            "--excitation", str(DATA / "rhodamine6g_ethanol_photochemcad_molar_extinction.csv"),
            "--excitation-kind", "relative", "--emission", str(DATA / "rhodamine6g_ethanol_photochemcad_emission.csv"),
            "--quantum-yield", "0.95")
    assert r.exit_code == 2 and "M^-1 cm^-1" in r.output


def test_an_imported_dye_is_simulated_by_id(cli, tmp_path):
    assert _import(cli).exit_code == 0
    scene = {"geometry": {"kind": "cuvette", "inner_size_cm": [1, 1, 1], "n_medium": 1.0},
             "medium": {"fluorophores": [{"dye": "my_fluorescein", "concentration_M": 1e-7}]},
             "source": {"kind": "pencil", "wavelength_nm": 488}, "detectors": [{"name": "side", "face": "+y"}],
             "spectral_grid": {"start_nm": 400, "stop_nm": 700, "step_nm": 1}, "photons": 20000, "seed": 3}
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    r = cli("simulate", str(path))
    assert r.exit_code == 0, r.output
    result = json.loads(r.stdout)
    assert result["provenance"]["records"][0]["id"] == "my_fluorescein"
    assert result["detectors"]["side"]["fluorescence_total"] > 0
