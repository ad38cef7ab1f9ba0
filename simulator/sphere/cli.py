"""``fluorosim sphere FILE.rxt --out DIR``: posteriors of mu_a, mu_s' and g for every row of an IAD file
(:func:`simulator.sphere.invert_file`). A malformed file exits with status 2 naming the line and the value."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..clitools import err, fail


def sphere(
    file: Annotated[Path, typer.Argument(help="IAD input file (.rxt, version IAD1).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder: summary.json, table.csv, properties.png, "
                                      "medium.json (with wavelengths).")],
    sigma_abs: Annotated[float, typer.Option(help="Absolute standard deviation of each reading.")] = 0.002,
    sigma_rel: Annotated[float, typer.Option(help="Relative standard deviation of each reading.")] = 0.01,
    g: Annotated[float, typer.Option(help="Anisotropy when the file has no M_U (IAD's -g; default 0).")] = 0.0,
    photons: Annotated[int, typer.Option(help="Photons per emulator design simulation.")] = 200_000,
    design_points: Annotated[int | None, typer.Option(help="Emulator design simulations (default 64 with "
                                                      "fitted g, 32 with g fixed).")] = None,
    max_steps: Annotated[int, typer.Option(help="Most emcee steps per row (it stops earlier once the "
                                           "autocorrelation time settles).")] = 3000,
    seed: Annotated[int, typer.Option(help="Seed of the design, the simulations and the chains.")] = 0,
    threads: Annotated[int | None, typer.Option(help="Numba threads (default: all cores).")] = None,
) -> None:
    """Posteriors of the optical properties of the sample in an integrating-sphere file (.rxt)."""
    # CLI start-up laziness: the inversion (numba, emcee, matplotlib) is imported when the command runs
    from .inverse import NoiseModel, Settings, SphereInversionError, invert
    from .report import write_outputs
    from .rxt import RxtError, read_rxt

    if not (sigma_abs >= 0 and sigma_rel >= 0 and sigma_abs + sigma_rel > 0):
        fail(f"--sigma-abs {sigma_abs:g} and --sigma-rel {sigma_rel:g}: must be >= 0 and not both 0")
    if not -1 < g < 1:
        fail(f"--g {g:g}: must be in (-1, 1)")
    if photons < 1000:
        fail(f"--photons {photons}: must be >= 1000")
    if design_points is not None and design_points < 8:
        fail(f"--design-points {design_points}: must be >= 8")
    try:
        rxt = read_rxt(file)
    except RxtError as exc:
        fail(str(exc))
    if max_steps < 100:
        fail(f"--max-steps {max_steps}: must be >= 100")
    settings = Settings(photons=photons, design_points=design_points, seed=seed, g_fixed=g, threads=threads,
                        max_steps=max_steps, check_every=min(250, max_steps // 4))
    try:
        summary = invert(rxt, noise=NoiseModel(sigma_abs, sigma_rel), settings=settings)
    except SphereInversionError as exc:
        fail(str(exc))
    files = write_outputs(summary, out)
    err.print(f"{len(summary['rows'])} rows inverted in {summary['elapsed_s']:.1f} s; wrote "
              + ", ".join(files.values()), highlight=False, soft_wrap=True)
