"""The ``fluorosim`` command line.

``fluorosim simulate SCENE.json [--photons N] [--seed S] [--estimator E] [--quality Q | --target-relative-error
E] [--time-budget S] [--threads T] [--scheduler tcp://HOST:PORT] [--output OUT.json]`` validates the scene,
runs it (on a Dask cluster with ``--scheduler``: same result) and writes the result as JSON \
(stdout without ``--output``); a progress bar appears on stderr once a run
has taken more than a second. A bad scene exits with status 2 and one line per problem, naming the field. With
cameras in the scene and ``--output OUT.json``, each camera's arrays go to ``OUT.camera-NAME.npz`` and its sRGB
rendering to ``OUT.camera-NAME.png``.

``fluorosim reproduce abdellah2017 [--out DIR] [--quality quick|standard|reference]`` reproduces the experiment of
Abdellah et al. 2017 (:mod:`simulator.reproduce.abdellah2017`).
``fluorosim dyes ...`` is :mod:`spectra_db.cli`; ``fluorosim serve`` (the HTTP service) is :mod:`service.cli`.
"""

from __future__ import annotations

import atexit
import gc
import importlib
import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from typer.core import TyperCommand, TyperGroup

from .clitools import err, fail, format_validation_error, open_runner
from .jsonlimits import depth_problem

if TYPE_CHECKING:  # rich.progress is imported when a bar first appears (CLI start-up laziness)
    from rich.progress import Progress, TaskID

LAZY_COMMANDS: dict[str, tuple[str, str, str]] = {
    "dyes": ("spectra_db.cli", "app", "Measured dye, protein and solvent spectra (the spectra database)."),
    "calibrate": ("simulator.calibration.cli", "calibrate", "Calibrate the scene's parameters against a measured "
                  "spectrum (emcee on an emulated forward model)."),
    "sphere": ("simulator.sphere.cli", "sphere", "Posteriors of the optical properties of the sample in an "
               "integrating-sphere file (.rxt)."),
    "serve": ("service.cli", "serve", "Serve spectra queries and simulation / calibration jobs over HTTP "
              "(docs/service.md)."),
    "keys": ("service.keys_cli", "app", "API keys of the HTTP service (docs/service.md, Security)."),
    "eem": ("simulator.eem_cli", "eem", "Simulate the excitation-emission matrix of SCENE: one run per excitation "
            "wavelength."),
    "inner-filter": ("simulator.eem_cli", "inner_filter", "Simulated inner-filter correction factors of SCENE beside "
                     "the absorbance formula's."),
}
"""Sub-commands defined in other modules: ``name: (module, attribute, the one-line help of fluorosim --help)``.
Their modules (the database, the service, emcee, the simulator) are imported only when the sub-command runs, so
that ``fluorosim --help`` starts in a fraction of a second (issue 18); tests/simulator/test_cli_startup.py checks
that each line here is the command's own first docstring line."""


def load_lazy_command(name: str) -> Any:
    """The (typer's click) command of the lazily registered sub-command ``name`` (imports its module)."""
    module, attribute, _ = LAZY_COMMANDS[name]
    target: Any = getattr(importlib.import_module(module), attribute)  # CLI start-up laziness: on use
    command: Any
    if isinstance(target, typer.Typer):
        command = typer.main.get_group(target)
    else:
        single = typer.Typer(add_completion=False)
        single.command(name)(target)
        command = typer.main.get_command(single)
    command.name = name
    return command


class _LazyGroup(TyperGroup):
    """The top-level group: :data:`LAZY_COMMANDS` are listed from their one-line help and loaded when invoked."""

    # (typer's own click types: Any keeps the overrides free of its private module's names)
    def list_commands(self, ctx: Any) -> list[str]:
        return [*super().list_commands(ctx), *(n for n in LAZY_COMMANDS if n not in self.commands)]

    def get_command(self, ctx: Any, cmd_name: str) -> Any:
        if cmd_name in LAZY_COMMANDS and cmd_name not in self.commands:
            # listed in --help: a stand-in with the help line, without importing the module
            return TyperCommand(cmd_name, help=LAZY_COMMANDS[cmd_name][2])
        return super().get_command(ctx, cmd_name)

    def resolve_command(self, ctx: Any, args: list[str]) -> Any:
        name = args[0] if args else None
        if name in LAZY_COMMANDS and name not in self.commands:
            self.add_command(load_lazy_command(name), name)
        return super().resolve_command(ctx, args)


app = typer.Typer(cls=_LazyGroup, add_completion=False, no_args_is_help=True, help="fluorosim: spectral Monte "
                  "Carlo of fluorescent, scattering media in slabs and cuvettes.")


def _read_scene(path: Path):
    from .scene import Scene  # CLI start-up laziness: loaded when the sub-command runs

    try:
        text = path.read_text()
    except OSError as exc:
        fail(f"cannot read scene file {str(path)!r}: {exc.strerror or exc}")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        fail(f"{path}: not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}")
    except RecursionError:
        fail(f"{path}: not valid JSON: nested too deeply")
    if not isinstance(data, dict):
        fail(f"{path}: a scene must be a JSON object")
    if (why := depth_problem(data)) is not None:  # before resolve's deepcopy and the validators recurse
        fail(f"{path}: {why}")
    return Scene, data


class _LazyProgress:
    """A rich progress bar on stderr that appears only after ``delay_s`` seconds."""

    def __init__(self, delay_s: float = 1.0, enabled: bool = True):
        self.t0 = time.perf_counter()
        self.delay_s = delay_s
        self.enabled = enabled
        self.bar: Progress | None = None
        self.task: TaskID | None = None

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
        assert self.task is not None  # added with the bar
        self.bar.update(self.task, completed=done)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


class _CompileNotice:
    """Says on stderr when numba compiles a kernel (the first run in an environment: later runs load it from the
    cache), with its estimated duration and, on a terminal, a progress bar of the functions compiled so far."""

    def __init__(self, bar: bool):
        from .compiling import CompileWatcher  # CLI start-up laziness: numba loads when a run starts

        self.watcher = CompileWatcher(self._event)
        self.show_bar = bar
        self.bar: Progress | None = None
        self.task: TaskID | None = None
        self.t0 = 0.0
        self.estimate = 0.0
        self.functions = 0

    def _event(self, kind: str, name: str, depth: int) -> None:
        from .compiling import compile_estimate_s  # CLI start-up laziness: numba loads when a run starts

        now = time.perf_counter()
        if depth == 0 and kind == "start":
            self.t0, self.estimate, self.functions = now, compile_estimate_s(name), 0
            err.print(f"compiling kernels, once: ~{self.estimate:.0f} s ({name.rsplit('.', 2)[-2]}; cached for "
                      "later runs)", highlight=False)
            if self.show_bar:
                from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

                self.bar = Progress(SpinnerColumn(), TextColumn("compiling"), BarColumn(),
                                    TextColumn("{task.fields[functions]} functions"), TimeElapsedColumn(),
                                    console=err, transient=True)
                self.bar.start()
                self.task = self.bar.add_task("compile", total=self.estimate, functions=0)
        elif depth == 0:
            self._stop()
            err.print(f"compiled in {now - self.t0:.1f} s", highlight=False)
        else:
            self.functions += kind == "end"
            if self.bar is not None and self.task is not None:
                self.bar.update(self.task, completed=min(now - self.t0, 0.95 * self.estimate),
                                functions=self.functions)

    def _stop(self) -> None:
        if self.bar is not None:
            self.bar.stop()
            self.bar = None

    def __enter__(self):
        self._installed = self.watcher.installed()
        self._installed.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self._stop()
        self._installed.__exit__(*exc)


_exit_hook: list[bool] = []


def _freeze_at_exit() -> None:
    """Leave the interpreter's last garbage collection out when this process exits (once per process).

    At exit, CPython's final collection walks every object left (numba's, SQLAlchemy's, pydantic's: a few hundred
    thousand): a quarter of a CPU second, a fifth of ``fluorosim dyes list`` (issue 18). :func:`gc.freeze` at exit
    (atexit handlers run before that collection) moves them out of its reach; the process's memory goes back to
    the system all the same, and modules are still torn down (their files flushed and closed)."""
    if not _exit_hook:
        atexit.register(gc.freeze)
        _exit_hook.append(True)


@app.callback()
def main() -> None:
    """fluorosim command line."""
    _freeze_at_exit()


@app.command()
def simulate(
    scene: Annotated[Path, typer.Argument(help="Scene JSON file.")],
    photons: Annotated[int | None, typer.Option(help="Override the scene's photon count.")] = None,
    seed: Annotated[int | None, typer.Option(help="Override the scene's seed.")] = None,
    estimator: Annotated[str | None, typer.Option(help="Override the scene's estimator: forward, "
                                                  "path_fluorescence, light_tracing or bidirectional "
                                                  "(docs/estimators.md).")] = None,
    quality: Annotated[str | None, typer.Option(help="Run to a preset relative error: quick (3%), standard (1%) "
                                                "or reference (0.3%). Without --photons, the scene's photons no "
                                                "longer cap the run (the cap is 1e9).")] = None,
    target_relative_error: Annotated[float | None, typer.Option(help="Run until the detected signal's relative "
                                                               "error is at most this (the scene's photons no "
                                                               "longer cap it, as for --quality).")] = None,
    time_budget: Annotated[float | None, typer.Option(help="Stop after about this many seconds.")] = None,
    threads: Annotated[int | None, typer.Option(help="Numba threads (default: all cores); the result does "
                                                "not depend on it.")] = None,
    scheduler: Annotated[str | None, typer.Option(help="Run the chunks on the Dask cluster of this scheduler "
                                                 "(tcp://HOST:PORT; needs fluorosim[dask]); the result does not "
                                                 "depend on it.")] = None,
    device: Annotated[str | None, typer.Option(help="Override the scene's device: cpu (the default), gpu (a CUDA "
                                               "GPU; needs fluorosim[gpu]) or auto (the GPU where one is "
                                               "found).")] = None,
    output: Annotated[Path | None, typer.Option("--output", "-o", help="Write the result JSON here.")] = None,
    progress: Annotated[bool, typer.Option(help="Show a progress bar on stderr for long runs.")] = True,
) -> None:
    """Simulate SCENE and print the result JSON (ledgers, detector spectra with standard errors, provenance)."""
    Scene, data = _read_scene(scene)
    if photons is not None:
        data["photons"] = photons
    elif quality is not None or target_relative_error is not None:
        # a target asked for on the command line is met: the scene's own photon count (a fixed-size run's) would
        # cap it silently (issue 18); --photons N caps it explicitly
        data.pop("photons", None)
    if seed is not None:
        data["seed"] = seed
    if estimator is not None:
        data["estimator"] = estimator
    if device is not None:
        data["device"] = device
    for key, value in (("quality", quality), ("target_relative_error", target_relative_error),
                       ("time_budget_s", time_budget)):
        if value is not None:
            data[key] = value
    from pydantic import ValidationError  # CLI start-up laziness: loaded when the sub-command runs

    from spectra_db.errors import DatabaseTooNew  # CLI start-up laziness: loaded when the sub-command runs

    from .resolve import validate_scene  # CLI start-up laziness: the simulator and the database load on use

    try:
        model = validate_scene(data)
    except ValidationError as exc:
        fail(f"invalid scene {str(scene)!r}:", format_validation_error(exc))
    except DatabaseTooNew as exc:
        fail(str(exc))
    if threads is not None:
        import numba

        if not 1 <= threads <= numba.config.NUMBA_NUM_THREADS:
            fail(f"--threads must be between 1 and {numba.config.NUMBA_NUM_THREADS} (got {threads})")
    from .api import simulate as run  # CLI start-up laziness: loaded when the sub-command runs

    runner = open_runner(scheduler)
    bar = _LazyProgress(enabled=progress and err.is_terminal)
    from .runners.gpu import GpuUnavailable  # CLI start-up laziness: loaded when the sub-command runs

    try:
        with _CompileNotice(bar=progress and err.is_terminal):
            result = run(model, threads=threads, progress=bar, runner=runner)
    except GpuUnavailable as exc:
        fail(str(exc))
    finally:
        bar.close()
        if runner is not None:
            runner.close()
    from rich.markup import escape

    for line in result.warnings:
        if line.startswith("the run stopped at"):  # api._stopping_warnings: a target not reached is said here too
            err.print(f"[bold yellow]warning:[/] {escape(line)}", highlight=False, soft_wrap=True)
    text = result.model_dump_json(indent=1)
    if output is None:
        sys.stdout.write(text + "\n")
    else:
        try:
            output.write_text(text + "\n")
        except OSError as exc:
            fail(f"cannot write {str(output)!r}: {exc.strerror or exc}")
        compiled = (f", plus {result.provenance.compile_s:.1f} s to compile or load the kernels"
                    if result.provenance.compile_s >= 0.05 else "")
        err.print(f"wrote {output} ({result.provenance.photons:,} photons in {result.elapsed_s:.2f} s{compiled})",
                  highlight=False)
        for path in _write_camera_files(result, output):
            err.print(f"wrote {path}", highlight=False)
        decay = _write_decay_plot(result, output)
        if decay is not None:
            err.print(f"wrote {decay}", highlight=False)


def _write_camera_files(result, output: Path) -> list[Path]:
    """Each camera's arrays (.npz), sRGB rendering (.png) and linear XYZ and spectral radiance (.exr) next to
    ``output``: OUT.camera-NAME.npz/.png/.exr."""
    import re

    from .camera import camera_png, save_exr  # CLI start-up laziness: loaded when the sub-command runs

    written = []
    for name, cam in result.cameras.items():
        safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", name)
        stem = f"{output.stem}.camera-{safe}"
        try:
            written.append(cam.save_npz(output.with_name(stem + ".npz")))
            written.append(camera_png(cam, output.with_name(stem + ".png"))[0])
            written.append(save_exr(cam, output.with_name(stem + ".exr")))
        except OSError as exc:
            fail(f"cannot write {str(output.with_name(stem))!r}.npz/.png/.exr: {exc.strerror or exc}")
    return written


def _write_decay_plot(result, output: Path) -> Path | None:
    """The time-resolved detectors' decays (all and fluorescence, and their IRF convolutions; log scale, per
    launched photon per ns) as OUT.decay.png next to ``output``; None when no detector has a time gate."""
    dets = {n: d for n, d in result.detectors.items() if d.time_ns is not None}
    if not dets:
        return None
    import matplotlib  # CLI start-up laziness: loaded only for time-resolved results

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # CLI start-up laziness (as above)

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, d in dets.items():
        step = d.time_ns[1] - d.time_ns[0] if len(d.time_ns) > 1 else 1.0
        for key, style in (("time_photons", "-"), ("time_fluorescence_photons", "--"), ("time_photons_irf", ":"),
                           ("time_fluorescence_photons_irf", "-.")):
            v = getattr(d, key)
            if v is not None and any(x > 0 for x in v):
                ax.step(d.time_ns, [x / step for x in v], style, where="mid", label=f"{name}: {key}")
    ax.set_yscale("log")
    ax.set_xlabel("time (ns)")
    ax.set_ylabel("detected photons per ns per launched photon")
    ax.legend(fontsize=7)
    path = output.with_name(f"{output.stem}.decay.png")
    try:
        fig.savefig(path, dpi=110, bbox_inches="tight")
    except OSError as exc:
        fail(f"cannot write {str(path)!r}: {exc.strerror or exc}")
    finally:
        plt.close(fig)
    return path


@app.command()
def warmup(
    kernel: Annotated[list[str] | None, typer.Option(
        "--kernel", metavar="NAME", help="Only this warm-up (repeatable): forward, path-fluorescence, forward-time, "
        "forward-features. Default: all.")] = None,
    check: Annotated[bool, typer.Option("--check", help="Exit with status 1 if any kernel had to compile (the "
                                        "cache did not hold it), e.g. to test a built image.")] = False,
) -> None:
    """Compile the kernels of README's quick start and of the service's workers into the numba cache."""
    import numba  # CLI start-up laziness: loaded when the sub-command runs

    from .api import WARMUPS, warm_kernels  # CLI start-up laziness: loaded when the sub-command runs

    names = list(dict.fromkeys(kernel)) if kernel else list(WARMUPS)
    for n in names:
        if n not in WARMUPS:
            fail(f"--kernel: unknown warm-up {n!r}; use one of {', '.join(WARMUPS)}")
    where = numba.config.CACHE_DIR or "__pycache__ folders beside the kernels' modules"
    err.print(f"numba cache: {where}", highlight=False)
    missed = []
    for name in names:
        (w,) = warm_kernels([name])
        if w.compiled:
            missed.append(name)
            err.print(f"{name}: compiled in {w.seconds:.1f} s ({', '.join(c.rsplit('.', 1)[-1] for c in w.compiled)})",
                      highlight=False)
        else:
            err.print(f"{name}: in the cache (loaded in {w.seconds:.1f} s)", highlight=False)
    if check and missed:
        err.print(f"[bold red]not cached:[/] {', '.join(missed)} (compiled now, into {where})", highlight=False)
        raise typer.Exit(1)


@app.command()
def reproduce(
    name: Annotated[str, typer.Argument(help="The experiment: abdellah2017.")],
    out: Annotated[Path, typer.Option("--out", help="Output folder (created).")] = Path("abdellah2017"),
    quality: Annotated[str, typer.Option(help="quick (minutes), standard or reference: photons per scene.")] = "quick",
    estimator: Annotated[str, typer.Option(help="The Figure 2 scenes' estimator (light_tracing; forward: every "
                                                "scene forward, the cameras too).")] = "light_tracing",
    threads: Annotated[int | None, typer.Option(help="Numba threads (default: all cores) of each of the two "
                                                "scenes run at once (one at a time with 1); the result does not "
                                                "depend on it.")] = None,
    test_quality: Annotated[bool, typer.Option(hidden=True, help="Tiny photon counts (the test suite).")] = False,
) -> None:
    """Reproduce a published experiment: writes figure2.png, figure3.png, summary.json and report.md into --out."""
    from .reproduce import REPRODUCTIONS  # CLI start-up laziness: loaded when the sub-command runs

    if name not in REPRODUCTIONS:
        fail(f"unknown experiment {name!r}; use one of {', '.join(REPRODUCTIONS)}")
    from .reproduce import abdellah2017 as mod  # CLI start-up laziness: loaded when the sub-command runs

    if quality not in mod.QUALITIES:
        fail(f"--quality must be one of {', '.join(mod.QUALITIES)} (got {quality!r})")
    if estimator not in mod.estimators():
        fail(f"--estimator must be one of {', '.join(mod.estimators())} (got {estimator!r})")
    if threads is not None:
        import numba

        if not 1 <= threads <= numba.config.NUMBA_NUM_THREADS:
            fail(f"--threads must be between 1 and {numba.config.NUMBA_NUM_THREADS} (got {threads})")
    if out.exists() and not out.is_dir():
        fail(f"--out {str(out)!r} exists and is not a folder")
    q = mod.TEST_QUALITY if test_quality else mod.QUALITIES[quality]
    t0 = time.perf_counter()

    def progress(i: int, n: int, label: str) -> None:
        err.print(f"[{i + 1}/{n}] {label} ({time.perf_counter() - t0:.0f} s)", highlight=False)

    try:
        summary = mod.reproduce(out, q, estimator=estimator, threads=threads, progress=progress)
    except OSError as exc:
        fail(f"cannot write into {str(out)!r}: {exc.strerror or exc}")
    k = summary["checks"]
    err.print(f"wrote {out}/figure2.png, figure3.png, summary.json, report.md in {summary['wall_time_s']:.0f} s; "
              f"energy test {'passed' if summary['energy_test']['passed'] else 'FAILED'}; checks "
              f"{'passed' if k['passed'] else 'FAILED'} ({k['assessable']} assessable, {k['failed']} failed, "
              f"{k['not_assessable']} not assessable)", highlight=False)
    for dye, rows in summary["spectral_agreement"].items():
        a = rows.get(f"{mod.MAIN_CONCENTRATION_M:g}")
        if a is not None:
            err.print(f"  {dye} {mod.MAIN_CONCENTRATION_M:g} M, side: spectral angle "
                      f"{a['spectral_angle_deg']:.1f} deg, "
                      f"centroid shift {a['centroid_shift_nm']:+.1f} +- {a['centroid_shift_nm_stderr']:.1f} nm "
                      f"(expected {a['expected_centroid_shift_nm']:+.1f} +- "
                      f"{a['model_centroid_uncertainty_nm']:.1f} nm: "
                      f"{a['verdict'].replace('_', ' ')})", highlight=False)
        else:
            err.print(f"  {dye} {mod.MAIN_CONCENTRATION_M:g} M, side: too few fluorescence photons to assess",
                      highlight=False)
