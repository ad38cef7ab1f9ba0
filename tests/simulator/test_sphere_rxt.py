"""The IAD ``.rxt`` reader: the shipped files of iad (tests/data/sphere/SOURCES.md) and malformed variants.

Every malformed file must raise :class:`RxtError` naming the line and the value, and the command line must
exit with status 2 and print that message (issue 16: "exit 2 naming the line and the value").
"""

from pathlib import Path

import pytest
from typer.testing import CliRunner

from simulator.cli import app
from simulator.sphere.rxt import RxtError, parse_rxt, read_rxt

DATA = Path(__file__).resolve().parents[1] / "data" / "sphere"
IL_A = (DATA / "il_A.rxt").read_text()


def test_il_a_header_and_rows():
    # numbers as written in il_A.rxt (Royston 1994, iad tests/rxt/1_sphere)
    f = read_rxt(DATA / "il_A.rxt")
    i = f.instrument
    assert (i.n_sample, i.n_slide, i.thickness_mm, i.slide_thickness_mm, i.beam_diameter_mm, i.r_std) == (
        1.33, 1.507, 1.0, 1.0, 2.0, 0.99)
    assert i.num_spheres == 1 and f.readings == 3 and len(f.rows) == 10
    assert (i.r_sphere.d_sphere_mm, i.r_sphere.d_sample_mm, i.r_sphere.d_third_mm, i.r_sphere.d_detector_mm,
            i.r_sphere.r_wall) == (203.2, 20.3, 47.2, 1.0, 0.90457)
    assert i.r_sphere.a_sample == pytest.approx((20.3 / (2 * 203.2)) ** 2)
    assert f.rows[0]["m_r"] == 0.23869 and f.rows[0]["m_t"] == 0.36672 and f.rows[0]["m_u"] == 0.04728899
    assert f.rows[-1]["m_u"] == 0.18639 and not f.has_wavelengths


def test_wavelength_column_and_no_sphere():
    f = read_rxt(DATA / "sevick_A.rxt")
    assert f.instrument.num_spheres == 0 and f.readings == 2 and f.has_wavelengths
    assert [r["wavelength_nm"] for r in f.rows][:3] == [100.0, 119.0, 136.0]
    assert f.rows[0]["m_r"] == 0.05037 and f.rows[0]["m_t"] == 0.12226


def test_labelled_columns_and_zero_mu_is_unmeasured():
    text = IL_A.replace("3          # [mm] Number of measurements", "L r t u").split("#Vr")[0]
    text += "500 0.2 0.3 0.05\n510 0.2 0.3 0\n"
    f = parse_rxt(text)
    assert f.readings == 3 and f.rows[0]["wavelength_nm"] == 500 and f.rows[0]["m_u"] == 0.05
    assert f.rows[1]["m_u"] is None  # iad: an M_U of 0 means "not measured"


def _replace_line(text: str, startswith: str, new: str) -> str:
    lines = text.splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith(startswith))
    lines[k] = new
    return "\n".join(lines) + "\n"


def _line_of(text: str, startswith: str) -> int:
    return next(i for i, ln in enumerate(text.splitlines(), start=1) if ln.startswith(startswith))


BAD = {
    "magic": (IL_A.replace("IAD1", "IAD2", 1), "line 1", "IAD1"),
    "non_numeric": (_replace_line(IL_A, "1.0        # [mm] Thickness of sample", "1.0x # thickness"),
                    f"line {_line_of(IL_A, '1.0        # [mm] Thickness of sample')}", "'1.0x'"),
    "wall_above_1": (_replace_line(IL_A, "0.90457", "1.2 # wall"), f"line {_line_of(IL_A, '0.90457')}",
                     "wall reflectance = 1.2"),
    "wall_zero": (_replace_line(IL_A, "0.90457", "0 # wall"), f"line {_line_of(IL_A, '0.90457')}",
                  "wall reflectance = 0"),
    "port_larger_than_sphere": (_replace_line(IL_A, "20.3       # [mm] Sample Port", "250 # port"),
                                f"line {_line_of(IL_A, '20.3       # [mm] Sample Port')}",
                                "sample port diameter = 250"),
    "wrong_count": (IL_A.replace("0.20919\t0.42377\t0.09522752", "0.20919\t0.42377"),
                    f"line {_line_of(IL_A, '0.20919')}", "found 2"),
    "bad_row_value": (IL_A.replace("0.19130\t0.45461", "0.19130\tabc"), f"line {_line_of(IL_A, '0.19130')}",
                      "'abc'"),
    "reading_above_1": (IL_A.replace("0.16659\t0.50394", "1.6659\t0.50394"), f"line {_line_of(IL_A, '0.16659')}",
                        "wavelength"),
    "missing_lines": ("\n".join(IL_A.splitlines()[:12]) + "\n", "line 11", "missing line: expected number of spheres"),
    "no_rows": (IL_A.split("#Vr")[0], "line", "no data rows"),
    "spheres_3": (_replace_line(IL_A, "1          # Number of spheres", "3 # spheres"),
                  f"line {_line_of(IL_A, '1          # Number of spheres')}", "number of spheres = 3"),
    "unsupported_label": (IL_A.replace("3          # [mm] Number of measurements", "r t w"), "line",
                          "column label 'w'"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_malformed_file_names_line_and_value(case):
    text, where, what = BAD[case]
    with pytest.raises(RxtError) as exc:
        parse_rxt(text, "bad.rxt")
    msg = str(exc.value)
    assert where in msg and what in msg, msg


def test_cli_exit_2_names_line_and_value(tmp_path):
    text, where, _ = BAD["port_larger_than_sphere"]
    bad = tmp_path / "bad.rxt"
    bad.write_text(text)
    res = CliRunner().invoke(app, ["sphere", str(bad), "--out", str(tmp_path / "out")])
    assert res.exit_code == 2
    out = " ".join((res.stderr if hasattr(res, "stderr") else res.output).split())
    assert where in out and "250" in out, out
    assert not (tmp_path / "out").exists()
