"""Numba compilation, seen from outside the kernels: a clock for it, compiling a kernel before a run, an estimate.

A kernel compiles on its first call for a signature (or loads from the on-disk cache, ``cache=True``, in a few
tenths of a second). :class:`CompileClock` adds up the time numba spends compiling while it is installed (numba's
``numba:compile`` events, :mod:`numba.core.event`; a cache load is not a compilation), so that a result can report
its run time apart from the one-off compilation (``elapsed_s`` and ``provenance.compile_s``).
:func:`compile_for` compiles a chunk kernel for the types of its first call up front, in the calling thread, so
that the run's threads do not queue on numba's compiler lock and the time budget of a run starts after it, with
Python's cyclic garbage collector paused (:func:`gc_paused`).
"""

from __future__ import annotations

import gc
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numba
from numba.core import event

COMPILE_ESTIMATE_S = {
    "simulator.kernels.transport.run_chunks": 15.0,  # measured 16.3 s wall (compile_s) at load 2.8 (issue 18)
    "simulator.kernels.transport.run_chunks_plain": 13.0,  # measured 13.1-13.2 s (compile_s) at load 1.1 (issue 18)
    # measured 14.5-15.9 CPU s against 13.7-15.1 of run_chunks_plain, empty cache, same load (5.5-6.6; issue 22)
    "simulator.kernels.transport.run_chunks_time": 14.0,
    "simulator.kernels.weighted.run_weighted_chunks": 16.0,
    "simulator.kernels.path_fluorescence.run_path_chunks": 35.0,
    "simulator.kernels.camera.add_camera_events": 1.0,
    "simulator.kernels.light_tracing.run_chunks": 24.0,  # measured 23.9 CPU s at load average 2-4
    "simulator.kernels.camera_paths.run_camera_rows": 30.0,  # measured 29.7 CPU s at load average 9-13
    "simulator.kernels.bidirectional.run_chunks": 30.0,  # measured 29.6 CPU s at load average 5 (empty cache; cameras)
    "simulator.kernels.bidirectional.run_chunks_faces": 21.0,  # measured 20.0 CPU s at load average 4 (empty cache)
    # measured 45.8 and 9.5 CPU s at load average 5-9 (empty cache, run_pixel_rows after the chunk kernel)
    "simulator.kernels.path_camera.run_path_camera_chunks": 46.0,
    "simulator.kernels.path_camera.run_pixel_rows": 10.0,
}
"""Seconds a first compilation of each chunk kernel takes on one core: the CPU seconds it took on the 2-core
development machine (load average 6-9, 2026-12-17; compilation is single-threaded, so an idle core takes about
as long in wall time; docs/performance.md). What ``fluorosim simulate`` announces; other dispatchers count
``DEFAULT_ESTIMATE_S``."""

DEFAULT_ESTIMATE_S = 5.0


def dispatcher_name(dispatcher: Any) -> str:
    """``module.qualname`` of a numba dispatcher's Python function."""
    py = getattr(dispatcher, "py_func", dispatcher)
    return f"{py.__module__}.{py.__qualname__}"


def compile_estimate_s(name: str) -> float:
    """The announced compile time of the dispatcher called ``name`` (:func:`dispatcher_name`;
    :data:`COMPILE_ESTIMATE_S`)."""
    return COMPILE_ESTIMATE_S.get(name, DEFAULT_ESTIMATE_S)


class CompileWatcher(event.Listener):
    """A numba ``numba:compile`` listener that calls ``on_event(kind, name, depth)`` for the compilations started
    and ended in the thread that created it: ``kind`` is ``"start"`` or ``"end"``, ``name`` the dispatcher
    (:func:`dispatcher_name`), ``depth`` 0 for a compilation numba was asked for (a kernel's first call) and more
    for the functions it calls, compiled on the way. Install it with :meth:`installed`."""

    def __init__(self, on_event: Callable[[str, str, int], None] | None = None):
        self.thread = threading.get_ident()
        self.depth = 0
        self.on_event = on_event

    def on_start(self, ev: event.Event) -> None:
        if threading.get_ident() != self.thread:
            return
        if self.on_event is not None:
            self.on_event("start", dispatcher_name(ev.data["dispatcher"]), self.depth)
        self.depth += 1

    def on_end(self, ev: event.Event) -> None:
        if threading.get_ident() != self.thread:
            return
        self.depth -= 1
        if self.on_event is not None:
            self.on_event("end", dispatcher_name(ev.data["dispatcher"]), self.depth)

    def installed(self) -> Any:
        """Context manager: the listener receives numba's compile events while it is open."""
        return event.install_listener("numba:compile", self)


_clocks = threading.local()


class CompileClock(CompileWatcher):
    """Seconds spent compiling kernels, or loading them from numba's cache through :func:`compile_for`, in this
    thread while installed (:meth:`installed`): :attr:`seconds`. A compilation counts once (the outermost one:
    the functions a kernel calls compile inside it)."""

    def __init__(self) -> None:
        super().__init__(self._tick)
        self.seconds = 0.0
        self._t0 = 0.0

    @contextmanager
    def installed(self) -> Iterator[None]:
        stack = _clocks.__dict__.setdefault("stack", [])
        stack.append(self)
        try:
            with super().installed():
                yield
        finally:
            stack.remove(self)

    def _tick(self, kind: str, _name: str, depth: int) -> None:
        if depth == 0:
            if kind == "start":
                self._t0 = time.perf_counter()
            else:
                self.seconds += time.perf_counter() - self._t0


@contextmanager
def gc_paused() -> Iterator[None]:
    """Python's cyclic garbage collector off inside (as it was, after).

    Numba's compiler allocates millions of short-lived objects; each of the collector's full passes then walks every
    object of the interpreter (numba's, pydantic's, ...), and they were about 7% of the quick start's first
    compilation (1.6 of 23 CPU seconds, issue 18) and 0.1 of the 0.56 CPU seconds its kernel takes to load from
    the cache, for garbage that is freed all the same at the next collection after it."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def compile_for(kernel: Any, args: Sequence[Any]) -> None:
    """Compile (or load from the numba cache) the numba dispatcher ``kernel`` for the types of ``args`` now, in
    this thread; nothing when it is compiled for them already or is not a dispatcher.

    The clocks installed in this thread (:class:`CompileClock`) count a load from the cache too: a process's
    first kernel call also sets numba's CPU target up (its registries, a few tenths of a second), which is no
    more the simulation's time than the compilation is."""
    if not isinstance(kernel, numba.core.dispatcher.Dispatcher):
        return
    sig = tuple(numba.typeof(a) for a in args)
    if sig in kernel.overloads:
        return
    clocks = list(getattr(_clocks, "stack", []))
    before = [c.seconds for c in clocks]
    t0 = time.perf_counter()
    with gc_paused():
        kernel.compile(sig)
    dt = time.perf_counter() - t0
    for clock, seconds in zip(clocks, before, strict=True):
        clock.seconds = seconds + dt  # the compilation events inside, if any, are part of dt
