"""Speed of ``fluorosim sphere``: invert the 10 rows of iad's Intralipid file il_A.rxt (one sphere, M_R, M_T, M_U,
so (mu_a, mu_s', g) per row) with the default settings, and report the wall time by stage.

Usage::

    python bench/sphere.py [--threads T] [--photons N] [--design-points N] [--iad PATH/TO/iad]

Target (issue 16): a 10-row file in under 5 minutes on 2 cores. Baseline in the same run: one full simulation of
the emulator's design (the unit of its cost) and, with ``--iad``, the wall time of Prahl's iad program on the same
file (its default Monte Carlo lost-light correction), which gives point estimates only. The machine may be
shared: the figures say how loaded it was (os.getloadavg at start and end).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from simulator.sphere.forward import simulate_readings
from simulator.sphere.inverse import Settings, invert
from simulator.sphere.rxt import read_rxt

ROOT = Path(__file__).resolve().parents[1]

FILE = ROOT / "tests" / "data" / "sphere" / "il_A.rxt"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--photons", type=int, default=Settings.photons)
    ap.add_argument("--design-points", type=int, default=None)
    ap.add_argument("--iad", default=None, help="path of a built iad binary for the baseline")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    import numba

    numba.set_num_threads(a.threads)
    rxt = read_rxt(FILE)
    load0 = os.getloadavg()
    simulate_readings(rxt.instrument, 1.0, 20.0, 0.5, photons=1000, seed=1, threads=a.threads)  # compile/warm
    t = time.perf_counter()
    simulate_readings(rxt.instrument, 1.3, 28.0, 0.55, photons=a.photons, seed=2, threads=a.threads)
    one_sim = time.perf_counter() - t
    t = time.perf_counter()
    cpu0 = time.process_time()
    s = invert(rxt, settings=Settings(photons=a.photons, design_points=a.design_points, threads=a.threads))
    total = time.perf_counter() - t
    cpu = time.process_time() - cpu0
    iad_s = None
    if a.iad:
        with tempfile.TemporaryDirectory() as d:
            t = time.perf_counter()
            subprocess.run([a.iad, "-o", str(Path(d) / "out.txt"), str(FILE)], check=True, capture_output=True)
            iad_s = time.perf_counter() - t
    load1 = os.getloadavg()
    rows = s["rows"]
    out = {
        "file": FILE.name, "rows": len(rows), "threads": a.threads, "photons_per_simulation": a.photons,
        "total_s": total, "cpu_s": cpu, "pilot_s": s["pilot_elapsed_s"], "emulator_s": s["emulator"]["elapsed_s"],
        "simulations": s["emulator"]["simulations"], "emulators": s["emulator"]["count"],
        "sampling_s_per_row": sum(r["diagnostics"]["elapsed_s"] for r in rows) / len(rows),
        "converged_rows": sum(r["diagnostics"]["converged"] for r in rows),
        "baseline_one_simulation_s": one_sim, "baseline_iad_s": iad_s,
        "loadavg_start": load0, "loadavg_end": load1, "cpus": os.cpu_count(),
    }
    if a.json:
        print(json.dumps(out, indent=1))
        return
    print(f"{FILE.name}: {len(rows)} rows on {a.threads} threads ({os.cpu_count()} CPUs), load {load0[0]:.1f} -> "
          f"{load1[0]:.1f}")
    print(f"  fluorosim sphere total   {total:8.1f} s   (target < 300 s); CPU time {cpu:.1f} s")
    print(f"    pilot (AD) box         {out['pilot_s']:8.1f} s")
    print(f"    emulator               {out['emulator_s']:8.1f} s   ({out['simulations']} simulations of "
          f"{a.photons} photons)")
    print(f"    sampling per row       {out['sampling_s_per_row']:8.1f} s   ({out['converged_rows']}/{len(rows)} "
          "converged)")
    print(f"  baseline: one simulation {one_sim:8.2f} s")
    if iad_s is not None:
        print(f"  baseline: iad (point estimates, MC lost light) {iad_s:8.1f} s")


if __name__ == "__main__":
    main()
