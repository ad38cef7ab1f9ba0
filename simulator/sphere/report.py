"""Files of ``fluorosim sphere``: ``summary.json``, ``table.csv``, ``properties.png`` and, where the rows have
wavelengths, ``medium.json`` (the fitted mu_a(lambda), mu_s(lambda) = mu_s'/(1 - g) and g(lambda) as a
:class:`simulator.scene.Medium` that a scene can use)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from ..api import package_version
from ..scene import Medium

COLUMNS = ("row", "wavelength_nm", "M_R", "M_T", "M_U", "fit_M_R", "fit_M_T", "fit_M_U")
PARAMS = ("mu_a_per_cm", "mu_s_prime_per_cm", "g")


def medium_from_rows(rows: list[dict]) -> tuple[dict | None, str | None]:
    """The medium of the posterior medians (or None and why not)."""
    wl = [r["wavelength_nm"] for r in rows]
    if any(w is None for w in wl):
        return None, "the rows have no wavelengths"
    order = np.argsort(wl)
    w = [float(wl[i]) for i in order]
    mu_a = [rows[i]["mu_a_per_cm"]["median"] for i in order]
    g = [rows[i]["g"]["median"] for i in order]
    mu_s = [rows[i]["mu_s_prime_per_cm"]["median"] / (1.0 - gi) for i, gi in zip(order, g, strict=True)]
    data = {"absorption_per_cm": {"wavelength_nm": w, "values": mu_a},
            "scattering_per_cm": {"wavelength_nm": w, "values": mu_s},
            "anisotropy": {"wavelength_nm": w, "values": g}}
    try:
        Medium.model_validate(data)
    except ValidationError as exc:
        first = exc.errors(include_url=False)[0]
        return None, f"not a valid scene medium: {'.'.join(map(str, first['loc']))}: {first['msg']}"
    return data, None


def write_outputs(summary: dict, out: Path) -> dict[str, str]:
    """Write the output files into ``out`` (created); returns {kind: path}."""
    out.mkdir(parents=True, exist_ok=True)
    rows = summary["rows"]
    files = {}
    medium, why = medium_from_rows(rows)
    summary = {**summary, "fluorosim_version": package_version()}
    if medium is not None:
        (out / "medium.json").write_text(json.dumps(medium, indent=1))
        files["medium"] = str(out / "medium.json")
    else:
        summary["medium_skipped"] = why
    with open(out / "table.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(list(COLUMNS) + [f"{p}_{q}" for p in PARAMS for q in ("median", "p2_5", "p16", "p84", "p97_5")]
                   + ["converged"])
        for r in rows:
            m, f = r["measured"], r["fitted"]
            w.writerow([r["row"], r["wavelength_nm"], m["M_R"], m["M_T"], m["M_U"], f["M_R"], f["M_T"], f["M_U"]]
                       + [r[p][q] for p in PARAMS for q in ("median", "p2_5", "p16", "p84", "p97_5")]
                       + [r["diagnostics"]["converged"]])
    files["table"] = str(out / "table.csv")
    files["plot"] = str(out / "properties.png")
    summary["files"] = files
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
    files["summary"] = str(out / "summary.json")
    _plot(rows, out / "properties.png")
    return files


def _plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    has_wl = all(r["wavelength_nm"] is not None for r in rows)
    x = np.array([r["wavelength_nm"] if has_wl else r["row"] for r in rows], dtype=float)
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), constrained_layout=True)
    for ax, p, label in zip(axes, PARAMS, ("μa [1/cm]", "μs' [1/cm]", "g"), strict=True):
        med = np.array([r[p]["median"] for r in rows])
        lo = np.array([r[p]["p2_5"] for r in rows])
        hi = np.array([r[p]["p97_5"] for r in rows])
        ax.errorbar(x, med, yerr=[med - lo, hi - med], fmt="o", ms=3, capsize=2, label="median, 95% interval")
        ax.set_xlabel("wavelength [nm]" if has_wl else "row")
        ax.set_ylabel(label)
    axes[0].legend(fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)
