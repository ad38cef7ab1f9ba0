"""Regenerate the example scenes from the source spectra (a maintainer's tool; the simulator never runs it).

Usage::

    python examples/build_examples.py SPECTRA_DIR

``SPECTRA_DIR`` is a folder holding the CSV files named in ``examples/README.md`` (``wavelength_nm,value``, one
``#`` header line and one column-name line). The spectra are COPIED into the JSON scenes, so running the examples
needs nothing but the JSON files. Every transformation applied here (trimming to the spectral grid, clipping a
negative noise value, scaling a relative spectrum) is listed in ``examples/README.md``.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

GRID_LO_NM, GRID_HI_NM = 400.0, 700.0
"""Spectral grid of the two cuvette scenes (1 nm bins); inside the Pope & Fry water range (380-727.5 nm)."""

EGFP_EXT_AT_488 = 55900.0
"""FPbase ext_coeff of EGFP (M^-1 cm^-1), at its ex_max 488 nm."""


def read_csv(path: Path) -> tuple[list[float], list[float]]:
    """Wavelengths and values of a ``wavelength_nm,value`` CSV, values exactly as stored (parsed as float)."""
    rows = [r for r in csv.reader(path.read_text().splitlines()) if r and not r[0].startswith("#")]
    assert rows[0] == ["wavelength_nm", "value"], rows[0]
    w = [float(r[0]) for r in rows[1:]]
    v = [float(r[1]) for r in rows[1:]]
    return w, v


def trim(w: list[float], v: list[float], lo: float, hi: float) -> tuple[list[float], list[float]]:
    """Keep the native points with ``lo <= w <= hi``."""
    keep = [i for i, x in enumerate(w) if lo - 1e-9 <= x <= hi + 1e-9]
    return [w[i] for i in keep], [v[i] for i in keep]


def sig(x: float, digits: int = 6) -> float:
    """Round to ``digits`` significant figures."""
    return float(f"{x:.{digits}g}")


def mcml_slab() -> dict:
    return {
        "geometry": {"kind": "slab", "thickness_cm": 0.02, "n_medium": 1.0, "n_above": 1.0, "n_below": 1.0},
        "medium": {"absorption_per_cm": 10.0, "scattering_per_cm": 90.0, "anisotropy": 0.75},
        "source": {"kind": "pencil", "wavelength_nm": 500.0},
        "detectors": [{"name": "reflectance", "face": "top"}, {"name": "transmittance", "face": "bottom"}],
        "spectral_grid": {"start_nm": 500.0, "stop_nm": 500.0, "step_nm": 1.0},
        "photons": 1_000_000,
        "seed": 1,
    }


def cuvette_geometry() -> dict:
    return {"kind": "cuvette", "inner_size_cm": [1.0, 1.0, 4.5], "wall_thickness_cm": 0.125, "n_wall": 1.46,
            "n_medium": 1.333, "n_outside": 1.0}


def water(spectra: Path) -> dict:
    w, v = trim(*read_csv(spectra / "water_absorption_pope_fry_1997.csv"), GRID_LO_NM, GRID_HI_NM)
    return {"wavelength_nm": w, "values": v}


def side_detector() -> dict:
    # +y outer face is the plane y = 0.5 + 0.125 cm; its centre lies right above the middle of the beam path
    return {"name": "side", "face": "+y", "aperture_radius_cm": 0.2, "acceptance_half_angle_deg": 10.0,
            "centre_cm": [0.0, 0.625, 0.0]}


def fluorescein_cuvette(spectra: Path) -> dict:
    we, ve = trim(*read_csv(spectra / "fluorescein_basic_ethanol_photochemcad_molar_extinction.csv"),
                  GRID_LO_NM, GRID_HI_NM)
    ve = [max(x, 0.0) for x in ve]  # one negative noise value (-35.781 at 594.25 nm) clipped to 0
    wm, vm = read_csv(spectra / "fluorescein_basic_ethanol_photochemcad_emission.csv")  # 500-700 nm, all kept
    return {
        "geometry": cuvette_geometry(),
        "medium": {
            "absorption_per_cm": water(spectra),
            "scattering_per_cm": 0.0,
            "anisotropy": 0.0,
            "fluorophores": [{
                "name": "fluorescein",
                "concentration_M": 1e-6,
                "quantum_yield": 0.97,
                "extinction": {"wavelength_nm": we, "per_M_per_cm": ve},
                "emission": {"wavelength_nm": wm, "relative": vm},
            }],
        },
        "source": {"kind": "pencil", "wavelength_nm": 488.0, "face": "-x"},
        "detectors": [side_detector(), {"name": "transmitted", "face": "+x"}],
        "spectral_grid": {"start_nm": GRID_LO_NM, "stop_nm": GRID_HI_NM, "step_nm": 1.0},
        "photons": 1_000_000,
        "seed": 1,
    }


def egfp_scattering_cuvette(spectra: Path) -> dict:
    wx, vx = read_csv(spectra / "egfp_fpbase_excitation.csv")
    at_488 = vx[wx.index(488.0)]  # 0.9982 (the stored peak, 1.0, is at 489 nm)
    scale = EGFP_EXT_AT_488 / at_488
    wx, vx = trim(wx, vx, GRID_LO_NM, GRID_HI_NM)
    vx = [sig(x * scale) for x in vx]
    wm, vm = read_csv(spectra / "egfp_fpbase_emission.csv")  # 463-700 nm, all kept
    return {
        "geometry": cuvette_geometry(),
        "medium": {
            "absorption_per_cm": water(spectra),
            "scattering_per_cm": {"at_500nm_per_cm": 100.0, "power": 2.4},
            "anisotropy": 0.7,
            "fluorophores": [{
                "name": "EGFP",
                "concentration_M": 1e-5,
                "quantum_yield": 0.60,
                "extinction": {"wavelength_nm": wx, "per_M_per_cm": vx},
                "emission": {"wavelength_nm": wm, "relative": vm},
            }],
        },
        "source": {"kind": "pencil", "wavelength_nm": 488.0, "face": "-x"},
        "detectors": [side_detector(), {"name": "front", "face": "-x"}],
        "spectral_grid": {"start_nm": GRID_LO_NM, "stop_nm": GRID_HI_NM, "step_nm": 1.0},
        "photons": 200_000,
        "seed": 1,
    }


def dumps(obj, indent: int = 0) -> str:
    """JSON with objects indented and lists of numbers kept on one line (compact spectra)."""
    pad = "  " * indent
    if isinstance(obj, dict):
        items = [f'{pad}  {json.dumps(k)}: {dumps(v, indent + 1).lstrip()}' for k, v in obj.items()]
        return pad + "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(obj, list) and any(isinstance(x, (dict, list)) for x in obj):
        return pad + "[\n" + ",\n".join(dumps(x, indent + 1) for x in obj) + "\n" + pad + "]"
    return pad + json.dumps(obj)


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__)
        return 2
    spectra = Path(argv[1])
    scenes = {
        "mcml_slab.json": mcml_slab(),
        "fluorescein_cuvette.json": fluorescein_cuvette(spectra),
        "egfp_scattering_cuvette.json": egfp_scattering_cuvette(spectra),
    }
    for name, scene in scenes.items():
        (HERE / name).write_text(dumps(scene) + "\n")
        print(f"wrote {HERE / name}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
