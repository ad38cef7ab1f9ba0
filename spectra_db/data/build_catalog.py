#!/usr/bin/env python3
"""Maintainer script: rebuild the shipped spectra catalog from a folder of measured spectra.

Usage::

    python spectra_db/data/build_catalog.py SOURCE_DIR [--out OUT_DIR]
    python spectra_db/data/build_catalog.py --check [--out OUT_DIR]

SOURCE_DIR is the project's shared spectra folder (it must hold SOURCES.md, fluorophores.csv and the CSVs named
there). It is required: nothing here reads a shared folder by default, and the program itself never reads it at
run time. OUT_DIR defaults to the folder holding this script.

What it does:

* copies every CSV of SOURCE_DIR byte for byte into OUT_DIR (same names);
* derives ``ethanol_absorption_from_sani_2016_k.csv`` (mu_a = 4*pi*k/lambda, lambda in cm) from the ethanol k file;
* writes OUT_DIR/SOURCES.md (the source SOURCES.md with a short preface);
* writes OUT_DIR/catalog.json: every record with its scalars and, per spectrum, the provenance read from the
  tables of SOURCES.md (a "same" cell means the row above);
* validates the result (``--check`` runs only this step).

Standard library only.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import re
import shutil
import sys
from pathlib import Path

COPY_DATE = "2026-12-14"
CATALOG_VERSION = 2
"""2: adds the ``stardom_emission_correction`` instrument record (ADDED_HERE)."""

ETHANOL_K = "ethanol_refractive_index_imag_sani_2016.csv"
ETHANOL_MUA = "ethanol_absorption_from_sani_2016_k.csv"
ETHANOL_MUA_HEADER = (
    "# Ethanol (room temperature) absorption coefficient in cm^-1 DERIVED as mu_a = 4*pi*k/lambda "
    "(lambda in cm = lambda_nm * 1e-7) from ethanol_refractive_index_imag_sani_2016.csv "
    "(Sani & Dell'Oro 2016 k, via refractiveindex.info); same wavelengths as that file, values rounded to "
    "6 significant digits, no other processing"
)
ETHANOL_MUA_TRANSFORMATION = (
    "mu_a = 4 pi k / lambda (lambda in cm = lambda_nm * 1e-7), derived in spectra_db/data from "
    "ethanol_refractive_index_imag_sani_2016.csv, values rounded to 6 significant digits; the k file itself: "
    "wavelengths converted from micrometres to nm, refractiveindex.info table cut to a <=2500 nm subset"
)

ROLES = ("excitation", "emission", "two_photon_excitation", "absorption", "refractive_index", "extinction_index",
         "emission_correction")
UNITS = ("relative", "M^-1 cm^-1", "cm^-1", "1")
KINDS = ("protein", "dye", "solvent", "material", "instrument")

# Records added in spectra_db/data itself (not from the shared folder): their CSVs live here, their provenance is
# ADDED_SOURCES_MD (appended to SOURCES.md), and they are appended to the catalog after the shared ones.
STARDOM_MCORR = "emission_correction_staRdom_mcorrs_4nm.csv"
STARDOM_LICENSE = "AGPL (staRdom DESCRIPTION 'License: AGPL')"
ADDED_HERE = [{
    "id": "stardom_emission_correction", "name": "Spectrofluorometer emission correction (drEEM/staRdom example)",
    "kind": "instrument", "solvent": None, "extinction_peak_per_M_per_cm": None, "extinction_peak_nm": None,
    "quantum_yield": None, "excitation_max_nm": None, "emission_max_nm": None,
    "origin": "staRdom (Pucher et al. 2019, Water 11:2366), example correction files of its EEM tutorial",
    "license": STARDOM_LICENSE,
    "reference": "Pucher, Wuensch, Weigelhofer, Murphy, Hein & Graeber 2019, Water 11:2366, doi 10.3390/w11112366",
    "notes": ("Emission correction factors c(lambda) of the spectrofluorometer behind staRdom's example EEMs (the "
              "instrument is not named in the file or the package documentation read here): a raw emission "
              "spectrum times c is the corrected one, so the detector's relative responsivity is 1/c "
              "(simulator: detectors[].responsivity = this record's id)."),
    "spectra": [{
        "role": "emission_correction", "variant": "mcorrs_4nm", "default": True, "file": STARDOM_MCORR,
        "units": "relative",
        "quantity": ("Emission correction factors, relative (dimensionless; multiply a raw emission spectrum by "
                     "them), 290-702 nm, 4 nm"),
        "origin": "staRdom example data (inst/extdata/CorrectionFiles/mcorrs_4nm.csv)",
        "repository": "MatthiasPucher/staRdom", "path": "inst/extdata/CorrectionFiles/mcorrs_4nm.csv",
        "commit": "daba3e4629dc76665d934815b372f6981e19373b", "license": STARDOM_LICENSE,
        "transformation": "none (the header line and the column names added here)",
    }],
}]
ADDED_SOURCES_MD = (
    "\n\n---\n\n<!-- Added in spectra_db/data (not in the shared folder) -->\n"
    "## Instrument correction curves (added in spectra_db/data)\n\n"
    "| file | quantity | repository | path | commit | original source | license as stated by repository |\n"
    "|---|---|---|---|---|---|---|\n"
    f"| {STARDOM_MCORR} | spectrofluorometer emission correction factors, relative (multiply a raw emission "
    "spectrum by them; the detector responsivity is their inverse); 290-702 nm, 4 nm | MatthiasPucher/staRdom | "
    "inst/extdata/CorrectionFiles/mcorrs_4nm.csv | daba3e4629dc76665d934815b372f6981e19373b (the stored version) | "
    "staRdom example data for its EEM tutorial (Pucher et al. 2019, Water 11:2366); the instrument is not named | "
    f"{STARDOM_LICENSE} |\n\n"
    "The values are those of the file; a `#` header line and the `wavelength_nm,value` column names were added.\n"
)
HEX40 = re.compile(r"\b[0-9a-f]{40}\b")

# What was done to each source file before it reached the shared folder (SOURCES.md preamble + file headers).
T_NONE = "none"
T_PUBSPECTRA = "zero padding outside the nonzero range trimmed from the PubSpectra 1 nm grid"
T_RII_SUBSET = ("wavelengths converted from micrometres to nm; refractiveindex.info table cut to a wavelength "
                "subset ({})")
T_SEGELSTEIN = "wavelengths converted from micrometres to nm; Segelstein 1981 table cut to a 200-2500 nm subset"
TRANSFORMATION = {
    "egfp_fpbase_excitation.csv": T_NONE,
    "egfp_fpbase_emission.csv": T_NONE,
    "egfp_fpbase_2p_excitation.csv": T_NONE,
    "mcherry_fpbase_excitation.csv": T_NONE,
    "mcherry_fpbase_emission.csv": T_NONE,
    "mcherry_fpbase_2p_excitation.csv": T_NONE,
    "fluorescein_basic_ethanol_photochemcad_molar_extinction.csv": T_NONE,
    "fluorescein_basic_ethanol_photochemcad_emission.csv": T_NONE,
    "rhodamine6g_ethanol_photochemcad_molar_extinction.csv": T_NONE,
    "rhodamine6g_ethanol_photochemcad_emission.csv": T_NONE,
    "quinine_sulfate_H2SO4_photochemcad_molar_extinction.csv": T_NONE,
    "quinine_sulfate_H2SO4_photochemcad_emission.csv": T_NONE,
    "fluorescein_0.1M_NaOH_pubspectra_excitation.csv": T_PUBSPECTRA,
    "fluorescein_0.1M_NaOH_pubspectra_emission.csv": T_PUBSPECTRA,
    "alexafluor488_H2O_pubspectra_excitation.csv": T_PUBSPECTRA,
    "alexafluor488_H2O_pubspectra_emission.csv": T_PUBSPECTRA,
    "cy5_PBS_pubspectra_excitation.csv": T_PUBSPECTRA,
    "cy5_PBS_pubspectra_emission.csv": T_PUBSPECTRA,
    "quinine_sulfate_0.5M_H2SO4_pubspectra_excitation.csv": T_PUBSPECTRA,
    "quinine_sulfate_0.5M_H2SO4_pubspectra_emission.csv": T_PUBSPECTRA,
    "water_absorption_pope_fry_1997.csv": T_NONE,
    "water_absorption_buiteveld_1994.csv": T_NONE,
    "water_refractive_index_real_segelstein_1981.csv": T_SEGELSTEIN,
    "water_refractive_index_imag_segelstein_1981.csv": T_SEGELSTEIN,
    "water_absorption_from_segelstein_1981_k.csv": "mu_a = 4 pi k / lambda, derived in the shared folder",
    "water_refractive_index_real_hale_querry_1973.csv": T_RII_SUBSET.format("200-2400 nm"),
    "ethanol_refractive_index_real_sani_2016.csv": T_RII_SUBSET.format("<=2500 nm"),
    "ethanol_refractive_index_imag_sani_2016.csv": T_RII_SUBSET.format("<=2500 nm"),
    "polystyrene_refractive_index_real_zhang_2020.csv": T_RII_SUBSET.format("<=2000 nm"),
    "polystyrene_refractive_index_imag_zhang_2020.csv": T_RII_SUBSET.format("<=2000 nm"),
    "intralipid20_refractive_index_real_ding_2005.csv": T_NONE,
    ETHANOL_MUA: ETHANOL_MUA_TRANSFORMATION,
}

# Record-level text (references and caveats) taken from SOURCES.md; caveats marked "observed" were checked in the
# files themselves.
FPBASE_DELETED = ("The FPbase fixture (backend/tests_e2e/fixtures/test_data.json) was deleted from "
                  "tlambert03/FPbase in the commit after 66448930138ad6ee064a5b3bf2cc4a8a1711f0b8, "
                  "38c34d3001b7eb007a9bca6a06fad786812dad2c.")
PCAD_REF = ("PhotochemCAD database (Lindsey lab; Du et al. 1998 Photochem. Photobiol. 68:141; Dixon, Taniguchi & "
            "Lindsey 2005 Photochem. Photobiol. 81:212), compound {}; scalars from yaxue1123/photochemcad "
            "sql/records.sql (commit ff7d4cc8f9fa16975b383ca21bbe60ac31f7a08e; no license stated): {}")
PUBSPECTRA_NOTE = ("McNamara-Boswell PubSpectra compilation as stored in ISET/isetfluorescence; the primary source is "
                   "not recorded in the .mat. Relative spectra only: no source read states a molar extinction or "
                   "quantum yield, so the record cannot be simulated until a user supplies them. License: "
                   "non-commercial/research use (ISET/isetfluorescence README).")
RECORD_TEXT: dict[str, dict[str, str | None]] = {
    "egfp": {
        "reference": "Cormack, Valdivia & Falkow 1996, Gene 173:33, doi 10.1016/0378-1119(95)00685-0",
        "notes": (
            "FPbase scalars from the fixture (proteins.state pk 93): ex_max 488 nm, em_max 507 nm, ext_coeff 55900 "
            "M^-1 cm^-1, qy 0.60, brightness 33.54, pKa 6.0, lifetime 2.6 ns, twop_ex_max 927 nm, twop_peakGM 39.64. "
            "The emission data itself peaks at 511 nm, not at the 507 nm em_max. Observed: the 1P excitation data "
            "peaks at 489 nm (0.9982 at 488 nm). The FPbase spectrum records' reference and source fields are empty. "
            "2P spectrum: FPbase (no reference field); the EGFP reference list in the fixture includes "
            "Drobizhev et al. 2011, Nat. Methods 8:393, doi 10.1038/nmeth.1596. The absolute molar extinction "
            "spectrum is the relative excitation scaled so that its value at extinction_peak_nm equals "
            "extinction_peak_per_M_per_cm. "
            + FPBASE_DELETED),
    },
    "mcherry": {
        "reference": "Shaner et al. 2004, Nat. Biotechnol. 22:1567, doi 10.1038/nbt1037",
        "notes": (
            "FPbase scalars from the fixture (proteins.state pk 336): ex_max 587 nm, em_max 610 nm, ext_coeff 72000 "
            "M^-1 cm^-1, qy 0.22, brightness 15.84, pKa 4.5, lifetime 1.4 ns, twop_ex_max 1086 nm, twop_peakGM 27.56. "
            "The mCherry 2P file is relative as stored: 1.0 at the 1086 nm band, rising to 3.6957 at its 740 nm start "
            "(not renormalized). The FPbase spectrum records' reference and source fields are empty. 2P spectrum: "
            "FPbase (no reference field); the mCherry reference list in the fixture includes Drobizhev et al. 2011, "
            "doi 10.1038/nmeth.1596. The absolute molar extinction spectrum is the relative excitation scaled so "
            "that its value at extinction_peak_nm equals extinction_peak_per_M_per_cm. " + FPBASE_DELETED),
    },
    "fluorescein_ethanol": {
        "reference": PCAD_REF.format("N01", "eps 92300 at 500.25 nm in basic ethanol (Seybold 1969b); QY 0.97 in "
                                            "basic ethanol (Seybold 1969b)"),
        "notes": (
            "The PhotochemCAD molar extinction has noise, including negative values, at the edges as in the source "
            "(observed: one negative value, -35.781 at 594.25 nm, and noisy values of about 90-260 near 600 nm). "
            "File peak 92302 at 500.25 nm (stated 92300). Emission relative, peak 1 at 540 nm."),
    },
    "rhodamine6g_ethanol": {
        "reference": PCAD_REF.format("N13", "eps 116000 at 529.75 nm in ethanol (Yuan 2012); QY 0.95 in ethanol "
                                            "(Kubin 1982)"),
        "notes": (
            "File peak 116000 at 529.75 nm. Observed (not stated in SOURCES.md): the PhotochemCAD molar extinction "
            "has 133 negative noise values between 581 and 698.75 nm (minimum -225.07), as in the source. "
            "Emission relative, peak 1 at 552 nm."),
    },
    "quinine_sulfate": {
        "reference": PCAD_REF.format("E26", "eps 5700 at 349 nm in 0.5 M H2SO4 (cited as 5700 at 345 nm, Irvin "
                                            "1948); QY 0.546 in 1 N H2SO4 (Eaton 1988)"),
        "notes": (
            "Emission solvent per the PhotochemCAD record: 1 N H2SO4 (\"H2SO4 aq (1 N)\"); absorption in 0.5 M "
            "H2SO4; QY 0.546 in 1 N H2SO4. The extinction peak is stated at 349 nm (cited as 345 nm by Irvin 1948) "
            "but the file's maximum, 5700, is at 347.5 nm (5677.8 at 349 nm). Extra variant \"pubspectra\": "
            "McNamara-Boswell PubSpectra quinine sulfate in 0.5 M H2SO4 (as stored in ISET/isetfluorescence; primary "
            "source not recorded; non-commercial/research use), excitation relative with its largest value at the "
            "256 nm start (0.437 near 345-349 nm, zeros and noise beyond about 410 nm up to 718 nm), emission peak 1 "
            "at 451 nm."),
    },
    "fluorescein_naoh": {"reference": None, "notes": PUBSPECTRA_NOTE + " Excitation peak 1 at 493 nm, emission "
                                                                       "peak 1 at 513 nm."},
    "alexafluor488": {"reference": None, "notes": PUBSPECTRA_NOTE + " Excitation peak 1 at 493 nm, emission peak 1 "
                                                                    "at 517 nm."},
    "cy5": {"reference": None, "notes": PUBSPECTRA_NOTE + " Excitation peak 1 at 647 nm, emission peak 1 at 665 nm."},
}

TWO_PHOTON = {"egfp": "egfp_fpbase_2p_excitation.csv", "mcherry": "mcherry_fpbase_2p_excitation.csv"}

# (role, variant, default, file, units)
MEDIA = [
    {"id": "water", "name": "Water", "kind": "solvent",
     "origin": ("Pope & Fry 1997; Buiteveld, Hakvoort & Donze 1994; Segelstein 1981; Hale & Querry 1973 "
                "(per-spectrum provenance below)"),
     "license": ("per spectrum: MIT (raphidoc/aw; scottprahl/miepython), GPL (>= 2) (aphalo/photobiology), "
                 "CC0 1.0 (refractiveindex.info)"),
     "reference": ("Pope & Fry 1997, Appl. Opt. 36:8710; Buiteveld, Hakvoort & Donze 1994, Proc. SPIE 2258:174; "
                   "Segelstein 1981, M.S. thesis, Univ. Missouri-Kansas City; Hale & Querry 1973, Appl. Opt. 12:555"),
     "notes": ("Liquid water. The Segelstein 1981 absorption is derived from its k as mu_a = 4*pi*k/lambda (in the "
               "shared folder). Hale & Querry n is for 25 C."),
     "spectra": [
         ("absorption", "pope_fry_1997", True, "water_absorption_pope_fry_1997.csv", "cm^-1"),
         ("absorption", "buiteveld_1994", False, "water_absorption_buiteveld_1994.csv", "cm^-1"),
         ("absorption", "segelstein_1981", False, "water_absorption_from_segelstein_1981_k.csv", "cm^-1"),
         ("refractive_index", "segelstein_1981", True, "water_refractive_index_real_segelstein_1981.csv", "1"),
         ("refractive_index", "hale_querry_1973", False, "water_refractive_index_real_hale_querry_1973.csv", "1"),
         ("extinction_index", "segelstein_1981", True, "water_refractive_index_imag_segelstein_1981.csv", "1"),
     ]},
    {"id": "ethanol", "name": "Ethanol", "kind": "solvent",
     "origin": "Sani & Dell'Oro 2016 (via refractiveindex.info)",
     "license": "CC0 1.0",
     "reference": "Sani & Dell'Oro 2016, Opt. Mater. 60:137",
     "notes": ("Room temperature. The absorption spectrum was derived in spectra_db/data as mu_a = 4*pi*k/lambda "
               "(lambda in cm) from the Sani & Dell'Oro k. Grid 185.185-2494.97 nm."),
     "spectra": [
         ("refractive_index", "sani_2016", True, "ethanol_refractive_index_real_sani_2016.csv", "1"),
         ("extinction_index", "sani_2016", True, "ethanol_refractive_index_imag_sani_2016.csv", "1"),
         ("absorption", "sani_2016", True, ETHANOL_MUA, "cm^-1"),
     ]},
    {"id": "polystyrene", "name": "Polystyrene", "kind": "material",
     "origin": "Zhang et al. 2020 (via refractiveindex.info)",
     "license": "CC0 1.0",
     "reference": "Zhang et al. 2020, Appl. Opt. 59:2337",
     "notes": ("Bulk polystyrene n and k, for Mie calculations of microsphere suspensions. No tabulated "
               "polystyrene-microsphere mu_s(lambda) was found (SOURCES.md)."),
     "spectra": [
         ("refractive_index", "zhang_2020", True, "polystyrene_refractive_index_real_zhang_2020.csv", "1"),
         ("extinction_index", "zhang_2020", True, "polystyrene_refractive_index_imag_zhang_2020.csv", "1"),
     ]},
    {"id": "intralipid20", "name": "Intralipid 20%", "kind": "material",
     "origin": "Ding, Lu, Jacobs & Hu 2005 (as tabulated in MengXiangxi/Intralipid_optical_parameters)",
     "license": "GPL-3.0 (LICENSE)",
     "reference": "Ding, Lu, Jacobs & Hu 2005, JOSA A 22:1151",
     "notes": ("Refractive index of Intralipid 20% (s-polarized), 8 measured points, 325-1557 nm; no k given. "
               "Scattering of Intralipid: only formulas were found (van Staveren fit in VirtualPhotonics/VTS; "
               "Aernouts et al. 2014 in MengXiangxi/Intralipid_optical_parameters), no tabulated measurements "
               "(SOURCES.md)."),
     "spectra": [
         ("refractive_index", "ding_2005", True, "intralipid20_refractive_index_real_ding_2005.csv", "1"),
     ]},
]

SCALARS = ("extinction_peak_per_M_per_cm", "extinction_peak_nm", "quantum_yield", "excitation_max_nm",
           "emission_max_nm")


# --------------------------------------------------------------------------------------------------- reading
def read_spectrum_csv(path: Path) -> tuple[list[str], list[tuple[str, str]]]:
    """'#' lines, then 'wavelength_nm,value', then numeric rows with strictly increasing wavelengths."""
    lines = path.read_text(encoding="utf-8").splitlines()
    i = 0
    comments = []
    while i < len(lines) and lines[i].startswith("#"):
        comments.append(lines[i])
        i += 1
    if not comments:
        raise ValueError(f"{path.name}: no '#' header line")
    if i >= len(lines) or lines[i] != "wavelength_nm,value":
        raise ValueError(f"{path.name}: expected 'wavelength_nm,value' after the '#' lines")
    rows = []
    prev = -math.inf
    for n, line in enumerate(lines[i + 1:], start=i + 2):
        parts = line.split(",")
        if len(parts) != 2:
            raise ValueError(f"{path.name}:{n}: expected two columns: {line!r}")
        w, v = float(parts[0]), float(parts[1])
        if not (math.isfinite(w) and math.isfinite(v)):
            raise ValueError(f"{path.name}:{n}: non-finite number")
        if w <= prev:
            raise ValueError(f"{path.name}:{n}: wavelength {w} not above {prev}")
        prev = w
        rows.append((parts[0], parts[1]))
    if len(rows) < 2:
        raise ValueError(f"{path.name}: fewer than two rows")
    return comments, rows


def parse_sources_tables(text: str) -> dict[str, dict[str, str]]:
    """Rows of the markdown tables of SOURCES.md, keyed by file name; 'same' cells resolved from the row above."""
    out: dict[str, dict[str, str]] = {}
    header: list[str] | None = None
    prev: dict[str, str] | None = None
    for line in text.splitlines():
        if not line.startswith("|"):
            header, prev = None, None
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if header is None:
            header = cells
            continue
        if set("".join(cells)) <= set("-: "):
            continue
        if len(cells) != len(header):
            raise ValueError(f"SOURCES.md: row with {len(cells)} cells, header has {len(header)}: {line}")
        row = dict(zip(header, cells, strict=True))
        for key, val in row.items():
            if prev is None:
                continue
            if val == "same":
                row[key] = prev[key]
            elif key == "path" and val.startswith("same file, "):
                pk = re.fullmatch(r"same file, pk (\d+)", val)
                if not pk or not re.search(r"pk \d+", prev[key]):
                    raise ValueError(f"SOURCES.md: cannot resolve path cell {val!r}")
                row[key] = re.sub(r"pk \d+", f"pk {pk.group(1)}", prev[key], count=1)
        out[row["file"]] = row
        prev = row
    return out


def provenance(sources: dict[str, dict[str, str]], file: str) -> dict[str, str]:
    src_file = "ethanol_refractive_index_imag_sani_2016.csv" if file == ETHANOL_MUA else file
    row = sources[src_file]
    commits = HEX40.findall(row["commit"])
    if not commits:
        raise ValueError(f"SOURCES.md: no 40-hex commit for {src_file}")
    return {"origin": row["original source"], "repository": row["repository"], "path": row["path"],
            "commit": commits[0], "license": row["license as stated by repository"]}


# --------------------------------------------------------------------------------------------------- building
def derive_ethanol_absorption(src_k: Path, dst: Path) -> None:
    _, rows = read_spectrum_csv(src_k)
    buf = io.StringIO(newline="")
    buf.write(ETHANOL_MUA_HEADER + "\n")
    buf.write("wavelength_nm,value\n")
    for w, k in rows:
        mu_a = 4.0 * math.pi * float(k) / (float(w) * 1e-7)
        buf.write(f"{w},{mu_a:.6g}\n")
    dst.write_text(buf.getvalue(), encoding="utf-8", newline="")


def spectrum_entry(out_dir: Path, sources, role, variant, default, file, units) -> dict:
    comments, _ = read_spectrum_csv(out_dir / file)
    entry = {"role": role, "variant": variant, "default": default, "file": file, "units": units,
             "quantity": comments[0][2:] if comments[0].startswith("# ") else comments[0][1:]}
    entry.update(provenance(sources, file))
    entry["transformation"] = TRANSFORMATION[file]
    return entry


def scalar(cell: str) -> float | None:
    cell = cell.strip()
    return None if cell == "" else float(cell)


def build(source: Path, out_dir: Path) -> None:
    source, out_dir = source.resolve(), out_dir.resolve()
    if source == out_dir:
        raise SystemExit("SOURCE_DIR and OUT_DIR must differ")
    out_dir.mkdir(parents=True, exist_ok=True)
    sources_text = (source / "SOURCES.md").read_text(encoding="utf-8")
    sources = parse_sources_tables(sources_text)

    # 1. byte-identical copies of every CSV (including the scalar table fluorophores.csv)
    for f in sorted(source.glob("*.csv")):
        shutil.copyfile(f, out_dir / f.name)
    # 2. derived ethanol absorption
    derive_ethanol_absorption(source / ETHANOL_K, out_dir / ETHANOL_MUA)
    # 3. SOURCES.md with a preface
    preface = (
        "<!-- Preface added in spectra_db/data -->\n"
        f"These files were copied from the project's shared spectra folder on {COPY_DATE}. Every CSV is a "
        "byte-identical copy of the shared file of the same name (fluorophores.csv included: it is the table of "
        "scalar properties, not a spectrum; its values are in catalog.json), except "
        f"`{ETHANOL_MUA}`, which was created here: it is DERIVED as mu_a = 4*pi*k/lambda in cm^-1 "
        "(lambda in cm = lambda_nm * 1e-7) from `ethanol_refractive_index_imag_sani_2016.csv` (Sani & Dell'Oro "
        "2016 k via refractiveindex.info, polyanskiy/refractiveindex.info-database, database/data/organic/C2H6O - "
        "ethanol/nk/Sani.yml, commit 37773dce8128ccabcd9d5108d9958d6041244661, CC0 1.0), on the same wavelengths, "
        "values rounded to 6 significant digits. `catalog.json` lists every record and, per spectrum, the "
        "provenance given in the tables below. `build_catalog.py SOURCE_DIR` rebuilds this folder.\n"
        "The shared SOURCES.md follows unchanged.\n\n---\n\n"
    )
    (out_dir / "SOURCES.md").write_text(preface + sources_text + ADDED_SOURCES_MD, encoding="utf-8", newline="")

    # 4. records
    records = []
    with open(source / "fluorophores.csv", encoding="utf-8", newline="") as fh:
        reader = csv.DictReader(line for line in fh if not line.startswith("#"))
        for row in reader:
            rid = row["id"]
            exc_units = {"relative": "relative", "molar_extinction": "M^-1 cm^-1"}[row["excitation_kind"]]
            rec = {"id": rid, "name": row["name"], "kind": row["kind"], "solvent": row["solvent"] or None}
            for key in SCALARS:
                rec[key] = scalar(row[key])
            rec.update({"origin": row["origin"], "license": row["license"],
                        "reference": RECORD_TEXT[rid]["reference"], "notes": RECORD_TEXT[rid]["notes"]})
            specs = [
                spectrum_entry(out_dir, sources, "excitation", "default", True, row["excitation_file"], exc_units),
                spectrum_entry(out_dir, sources, "emission", "default", True, row["emission_file"], "relative"),
            ]
            if rid in TWO_PHOTON:
                specs.append(spectrum_entry(out_dir, sources, "two_photon_excitation", "default", True,
                                            TWO_PHOTON[rid], "relative"))
            if rid == "quinine_sulfate":
                specs.append(spectrum_entry(out_dir, sources, "excitation", "pubspectra", False,
                                            "quinine_sulfate_0.5M_H2SO4_pubspectra_excitation.csv", "relative"))
                specs.append(spectrum_entry(out_dir, sources, "emission", "pubspectra", False,
                                            "quinine_sulfate_0.5M_H2SO4_pubspectra_emission.csv", "relative"))
            rec["spectra"] = specs
            records.append(rec)
    for m in MEDIA:
        rec = {"id": m["id"], "name": m["name"], "kind": m["kind"], "solvent": None}
        for key in SCALARS:
            rec[key] = None
        rec.update({"origin": m["origin"], "license": m["license"], "reference": m["reference"],
                    "notes": m["notes"]})
        rec["spectra"] = [spectrum_entry(out_dir, sources, *s) for s in m["spectra"]]
        records.append(rec)

    records.extend(json.loads(json.dumps(ADDED_HERE)))
    catalog = {"catalog_version": CATALOG_VERSION, "records": records}
    (out_dir / "catalog.json").write_text(json.dumps(catalog, indent=2, ensure_ascii=False) + "\n",
                                          encoding="utf-8", newline="")
    check(out_dir, source)


# --------------------------------------------------------------------------------------------------- checking
def check(out_dir: Path, source: Path | None = None) -> None:
    cat = json.loads((out_dir / "catalog.json").read_text(encoding="utf-8"))
    assert list(cat) == ["catalog_version", "records"] and cat["catalog_version"] == CATALOG_VERSION
    rec_keys = ["id", "name", "kind", "solvent", *SCALARS, "origin", "license", "reference", "notes", "spectra"]
    spec_keys = ["role", "variant", "default", "file", "units", "quantity", "origin", "repository", "path",
                 "commit", "license", "transformation"]
    ids = [r["id"] for r in cat["records"]]
    assert len(ids) == len(set(ids)), "duplicate record ids"
    referenced = set()
    for r in cat["records"]:
        assert list(r) == rec_keys, (r["id"], list(r))
        assert r["kind"] in KINDS, r["id"]
        for key in SCALARS:
            assert r[key] is None or isinstance(r[key], float), (r["id"], key)
        defaults: dict[str, int] = {}
        pairs = set()
        for s in r["spectra"]:
            assert list(s) == spec_keys, (r["id"], list(s))
            assert s["role"] in ROLES and s["units"] in UNITS, (r["id"], s["file"])
            assert isinstance(s["default"], bool)
            assert (s["role"], s["variant"]) not in pairs, (r["id"], s["role"], s["variant"])
            pairs.add((s["role"], s["variant"]))
            defaults[s["role"]] = defaults.get(s["role"], 0) + int(s["default"])
            assert re.fullmatch(r"[0-9a-f]{40}", s["commit"]), (r["id"], s["file"])
            assert all(s[k] for k in ("origin", "repository", "path", "license", "transformation", "quantity"))
            comments, _ = read_spectrum_csv(out_dir / s["file"])  # exists and parses
            assert s["quantity"] == comments[0][2:], s["file"]
            referenced.add(s["file"])
        bad = {role: n for role, n in defaults.items() if n != 1}
        assert not bad, (r["id"], bad)
    present = {p.name for p in out_dir.glob("*.csv")} - {"fluorophores.csv"}
    assert present == referenced, ("unreferenced or missing CSVs", present ^ referenced)
    if source is not None:
        for name in sorted(present - {ETHANOL_MUA}) + ["fluorophores.csv"]:
            assert (out_dir / name).read_bytes() == (source / name).read_bytes(), f"{name} differs from the source"
        mine = (out_dir / "SOURCES.md").read_text(encoding="utf-8")
        assert mine.endswith((source / "SOURCES.md").read_text(encoding="utf-8"))
    # derived ethanol absorption agrees with its k file
    _, krows = read_spectrum_csv(out_dir / ETHANOL_K)
    _, arows = read_spectrum_csv(out_dir / ETHANOL_MUA)
    assert [w for w, _ in krows] == [w for w, _ in arows]
    for (w, k), (_, a) in zip(krows, arows, strict=True):
        expect = 4.0 * math.pi * float(k) / (float(w) * 1e-7)
        assert abs(float(a) - expect) <= 5e-6 * abs(expect), (w, a, expect)
    n_spec = sum(len(r["spectra"]) for r in cat["records"])
    print(f"ok: {len(cat['records'])} records, {n_spec} spectra, {len(present)} spectrum CSVs in {out_dir}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("source", nargs="?", type=Path, help="folder of measured spectra (with SOURCES.md)")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent, help="output folder")
    ap.add_argument("--check", action="store_true", help="only validate OUT_DIR (and compare with SOURCE if given)")
    args = ap.parse_args(argv)
    if args.check:
        check(args.out, args.source)
        return 0
    if args.source is None:
        ap.error("SOURCE_DIR is required")
    build(args.source, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
