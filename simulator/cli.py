"""The ``fluorosim`` command line.

``fluorosim simulate SCENE.json [--photons N] [--seed S] [--threads T] [--output OUT.json]`` validates the scene,
runs it and writes the result as JSON (stdout without ``--output``); a progress bar appears on stderr once a run
has taken more than a second. A bad scene exits with status 2 and one line per problem, naming the field.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Annotated

import typer
from pydantic import ValidationError

from .clitools import err, fail, format_validation_error

app = typer.Typer(add_completion=False, no_args_is_help=True, help="fluorosim: spectral Monte Carlo of "
                  "fluorescent, scattering media in slabs and cuvettes.")
def _read_scene(path: Path):
    from .scene import Scene

    try:
        text = path.read_text()
    except OSError as exc:
        fail(f"cannot read scene file {str(path)!r}: {exc.strerror or exc}")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        fail(f"{path}: not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}")
    if not isinstance(data, dict):
        fail(f"{path}: a scene must be a JSON object")
    return Scene, data


class _LazyProgress:
    """A rich progress bar on stderr that appears only after ``delay_s`` seconds."""

    def __init__(self, delay_s: float = 1.0, enabled: bool = True):
        self.t0 = time.perf_counter()
        self.delay_s = delay_s
        self.enabled = enabled
        self.bar = None
        self.task = None

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        if self.bar is None:
            if time.perf_counter() - self.t0 < self.delay_s or done >= total:
                return
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            self.bar = Progress(TextColumn("simulating"), BarColumn(), TextColumn("{task.completed:,}/{task.total:,}"
                                " photons"), TimeRemainingColumn(), console=err, transient=True)
            self.bar.start()
            self.task = self.bar.add_task("sim", total=total)
        self.bar.update(self.task, completed=done)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


@app.callback()
def main() -> None:
    """fluorosim command line."""


def _register_subcommands() -> None:
    from spectra_db.cli import app as dyes_app

    app.add_typer(dyes_app, name="dyes")

    from .calibration.cli import calibrate

    app.command("calibrate")(calibrate)


_register_subcommands()


@app.command()
def simulate(
    scene: Annotated[Path, typer.Argument(help="Scene JSON file.")],
    photons: Annotated[int | None, typer.Option(help="Override the scene's photon count.")] = None,
    seed: Annotated[int | None, typer.Option(help="Override the scene's seed.")] = None,
    threads: Annotated[int | None, typer.Option(help="Numba threads (default: all cores); the result does "
                                                "not depend on it.")] = None,
    output: Annotated[Path | None, typer.Option("--output", "-o", help="Write the result JSON here.")] = None,
    progress: Annotated[bool, typer.Option(help="Show a progress bar on stderr for long runs.")] = True,
) -> None:
    """Simulate SCENE and print the result JSON (ledgers, detector spectra with standard errors, provenance)."""
    Scene, data = _read_scene(scene)
    if photons is not None:
        data["photons"] = photons
    if seed is not None:
        data["seed"] = seed
    try:
        model = Scene.model_validate(data)
    except ValidationError as exc:
        fail(f"invalid scene {str(scene)!r}:", format_validation_error(exc))
    if threads is not None:
        import numba

        if not 1 <= threads <= numba.config.NUMBA_NUM_THREADS:
            fail(f"--threads must be between 1 and {numba.config.NUMBA_NUM_THREADS} (got {threads})")
    from .api import simulate as run

    bar = _LazyProgress(enabled=progress and err.is_terminal)
    try:
        result = run(model, threads=threads, progress=bar)
    finally:
        bar.close()
    text = result.model_dump_json(indent=1)
    if output is None:
        sys.stdout.write(text + "\n")
    else:
        try:
            output.write_text(text + "\n")
        except OSError as exc:
            fail(f"cannot write {str(output)!r}: {exc.strerror or exc}")
        err.print(f"wrote {output} ({result.provenance.photons:,} photons in {result.elapsed_s:.2f} s)",
                  highlight=False)
