"""Figures and CSV of job results (matplotlib's object API on the Agg canvas: no display, no pyplot state, so
figures can be drawn from several threads)."""

from __future__ import annotations

import io
import json

MAX_PANELS = 8


def result_csv(result_json: str) -> bytes:
    """The detector spectra of a simulation result as CSV: one row per detector and bin."""
    r = json.loads(result_json)
    lines = ["detector,wavelength_nm,photons_per_nm,photons_per_nm_stderr,fluorescence_photons_per_nm,"
             "fluorescence_photons_per_nm_stderr"]
    for name, d in r["detectors"].items():
        label = '"' + name.replace('"', '""') + '"' if any(c in name for c in ',"\n') else name
        for row in zip(d["wavelength_nm"], d["photons_per_nm"], d["photons_per_nm_stderr"],
                       d["fluorescence_photons_per_nm"], d["fluorescence_photons_per_nm_stderr"], strict=True):
            lines.append(label + "," + ",".join("" if v is None else repr(v) for v in row))
    return ("\n".join(lines) + "\n").encode()


def result_png(job_id: str, result_json: str) -> bytes:
    """A PNG of a simulation result: per detector, the detected spectrum with its standard error band and the
    fluorescence part; the provenance in the title."""
    # start-up laziness: matplotlib loads when the first plot is asked for, not with the service
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    r = json.loads(result_json)
    dets = list(r["detectors"].items())
    shown = dets[:MAX_PANELS] or [("no detector", None)]
    fig = Figure(figsize=(8, 2.6 * len(shown) + 0.8), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(shown), 1, squeeze=False)[:, 0]
    for ax, (name, d) in zip(axes, shown, strict=True):
        if d is None:
            ax.text(0.5, 0.5, "the scene has no detector", ha="center", va="center", transform=ax.transAxes)
            ax.set_axis_off()
            continue
        w = d["wavelength_nm"]
        y = [v or 0.0 for v in d["photons_per_nm"]]
        se = [v or 0.0 for v in d["photons_per_nm_stderr"]]
        f = [v or 0.0 for v in d["fluorescence_photons_per_nm"]]
        if len(w) == 1:
            ax.errorbar(w, y, yerr=se, fmt="o", label="detected")
        else:
            ax.plot(w, y, lw=1.2, label="detected")
            ax.fill_between(w, [a - b for a, b in zip(y, se, strict=True)],
                            [a + b for a, b in zip(y, se, strict=True)], alpha=0.3, label="± 1 standard error")
            ax.plot(w, f, "--", lw=1.0, label="fluorescence")
        positive = [v for v in y if v > 0]
        if positive and max(positive) > 50 * max(max(f), min(positive)):
            ax.set_yscale("log")  # an elastic line next to the fluorescence: show both
        ax.set_title(f"{name}: {d['total']:.4g} ± {d['total_stderr']:.2g} photons per launched photon", fontsize=9)
        ax.set_ylabel("photons / nm / photon", fontsize=8)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("wavelength (nm)")
    p = r.get("provenance", {})
    more = f"; {len(dets) - MAX_PANELS} more detectors in the result" if len(dets) > MAX_PANELS else ""
    fig.suptitle(f"job {job_id}: {p.get('photons', 0):,} photons, seed {p.get('seed')}, estimator "
                 f"{p.get('estimator')}, scene {str(p.get('scene_sha256', ''))[:12]}, fluorosim {p.get('version')}"
                 f"{more}", fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()
