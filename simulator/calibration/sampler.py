"""emcee's affine-invariant ensemble sampler with an autocorrelation-time stopping rule and a resumable chain.

Every ``check_every`` steps the integrated autocorrelation time tau of each sampled coordinate is estimated on the
whole chain (:func:`emcee.autocorr.integrated_time`, averaged over walkers, ``tol=0``); the run stops as converged
when the chain is at least ``tau_multiple`` x tau long for every coordinate and every tau moved by less than
``tau_rtol`` (relative) since the previous check, or unconverged at ``max_steps``. Summaries discard the first
``ceil(5 max tau)`` steps (at most half the chain) and thin by ``max(1, floor(min tau / 2))``.

The chain is emcee's HDF5 backend (group ``mcmc``), written every step; the file's root attribute
``calibration_key`` identifies the calibration (spec without the sampler's step settings, and data), so running
the same calibration again resumes the chain (walker positions and the sampler's random state) instead of starting
over.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import emcee
import h5py
import numpy as np

BURN_IN_TAUS = 5.0
GROUP = "mcmc"
FLUSH_EVERY = 100
"""Steps buffered in memory between writes of the HDF5 chain (an interrupted run loses at most these)."""


class BufferedHDFBackend(emcee.backends.HDFBackend):
    """emcee's HDF5 backend, writing ``FLUSH_EVERY`` steps at a time instead of opening the file every step.

    The file is the same as :class:`emcee.backends.HDFBackend` writes (readable by it); every read flushes first.
    Opening the file per step costs about 7 ms, far more than a step of the sampler.
    """

    def __init__(self, *args, flush_every: int = FLUSH_EVERY, **kwargs):
        super().__init__(*args, **kwargs)
        self.flush_every = int(flush_every)
        self._buffer: list[tuple[np.ndarray, np.ndarray, np.ndarray, tuple]] = []

    def _check(self, state, accepted):
        # the base class reads the file's shape and blob flags on every step; check against a cached shape
        if getattr(self, "_shape", None) is None:
            self._shape = tuple(int(x) for x in self.shape)
        if state.blobs is not None:
            raise ValueError("blobs are not supported by this backend")
        if state.coords.shape != self._shape or np.shape(accepted) != self._shape[:1]:
            raise ValueError(f"invalid dimensions; expected {self._shape} walkers x dimensions")

    def reset(self, nwalkers, ndim):
        self._buffer = []
        self._shape = None
        super().reset(nwalkers, ndim)

    def save_step(self, state, accepted):
        self._check(state, accepted)
        self._buffer.append((np.array(state.coords, dtype=float), np.array(state.log_prob, dtype=float),
                             np.asarray(accepted, dtype=bool).copy(), state.random_state))
        if len(self._buffer) >= self.flush_every:
            self.flush()

    def flush(self) -> None:
        """Write the buffered steps."""
        if not self._buffer:
            return
        with self.open("a") as f:
            g = f[self.name]
            it = int(g.attrs["iteration"])
            n = len(self._buffer)
            g["chain"][it:it + n] = np.stack([b[0] for b in self._buffer])
            g["log_prob"][it:it + n] = np.stack([b[1] for b in self._buffer])
            g["accepted"][:] += np.sum([b[2] for b in self._buffer], axis=0)
            for i, v in enumerate(self._buffer[-1][3]):
                g.attrs[f"random_state_{i}"] = v
            g.attrs["iteration"] = it + n
        self._buffer = []

    def grow(self, ngrow, blobs):
        self.flush()
        if blobs is not None:
            raise ValueError("blobs are not supported by this backend")
        super().grow(ngrow, blobs)

    @property
    def iteration(self):
        self.flush()
        return super().iteration

    @property
    def accepted(self):
        self.flush()
        return super().accepted

    @property
    def random_state(self):
        self.flush()
        return super().random_state

    def get_value(self, name, flat=False, thin=1, discard=0):
        self.flush()
        return super().get_value(name, flat=flat, thin=thin, discard=discard)

    def get_last_sample(self):
        self.flush()
        return super().get_last_sample()


class ChainMismatch(ValueError):
    """An existing chain file belongs to another calibration."""


@dataclass
class Chain:
    """What the sampler produced."""

    samples: np.ndarray
    """Flat post-burn-in, thinned samples (sampled coordinates), shape (S, D)."""
    log_prob: np.ndarray
    map_point: np.ndarray
    """The highest-posterior sample of the whole chain."""
    map_log_prob: float
    tau: np.ndarray
    steps: int
    walkers: int
    discard: int
    thin: int
    acceptance_fraction: float
    converged: bool
    tau_history: list[tuple[int, list[float]]] = field(default_factory=list)
    resumed_from: int = 0
    elapsed_s: float = 0.0
    log_prob_evaluations: int = 0


def make_moves(kind: str):
    """emcee proposal moves: "de" (differential evolution 80% and its snooker variant 20%, ter Braak & Vrugt
    2008; emcee's suggestion for correlated and bounded posteriors) or "stretch" (Goodman & Weare 2010, emcee's
    default)."""
    if kind == "stretch":
        return emcee.moves.StretchMove()
    return [(emcee.moves.DEMove(), 0.8), (emcee.moves.DESnookerMove(), 0.2)]


def _tau(chain: np.ndarray) -> np.ndarray:
    return np.asarray(emcee.autocorr.integrated_time(chain, tol=0, quiet=True), dtype=float)


def _converged(tau: np.ndarray, previous: np.ndarray | None, steps: int, multiple: float, rtol: float) -> bool:
    if not np.all(np.isfinite(tau)) or previous is None or not np.all(np.isfinite(previous)):
        return False
    return bool(np.all(multiple * tau < steps) and np.all(np.abs(previous - tau) / tau < rtol))


def open_backend(path: Path | None, key: str, walkers: int, ndim: int, *, overwrite: bool = False):
    """emcee backend at ``path`` (HDF5, resumable) or in memory (``path=None``); returns (backend, resumed steps).

    Raises
    ------
    ChainMismatch
        ``path`` holds a chain of another calibration (different key or shape) and ``overwrite`` is False.
    """
    if path is None:
        backend = emcee.backends.Backend()
        backend.reset(walkers, ndim)
        return backend, 0
    path = Path(path)
    if path.exists() and not overwrite:
        try:
            with h5py.File(path, "r") as f:
                stored = f.attrs.get("calibration_key")
                stored = stored.decode() if isinstance(stored, bytes) else stored
                has_group = GROUP in f
        except OSError as exc:
            raise ChainMismatch(f"{path} exists but is not an HDF5 chain file ({exc}); remove it or pass "
                                "--overwrite") from None
        if stored != key:
            raise ChainMismatch(f"{path} holds the chain of a different calibration (another spec or data); "
                                "use another --out folder or pass --overwrite")
        if has_group:
            backend = BufferedHDFBackend(str(path), name=GROUP)
            if backend.iteration > 0 and backend.shape == (walkers, ndim):
                return backend, int(backend.iteration)
    if path.exists():
        path.unlink()
    backend = BufferedHDFBackend(str(path), name=GROUP)
    backend.reset(walkers, ndim)
    with h5py.File(path, "a") as f:
        f.attrs["calibration_key"] = key
    return backend, 0


def run(log_prob: Callable[[np.ndarray], np.ndarray], initial: Callable[[], np.ndarray], *, backend, resumed: int,
        walkers: int, ndim: int, max_steps: int, check_every: int, seed: int, tau_multiple: float,
        tau_rtol: float, moves: str = "de", progress: Callable[[str, int, int], None] | None = None) -> Chain:
    """Sample until converged or ``max_steps`` (see the module docstring).

    Parameters
    ----------
    log_prob : callable
        Vectorized log posterior: (W, D) -> (W,).
    initial : callable
        Returns the starting positions, shape (walkers, D); called only for a fresh chain.
    backend : emcee backend
        From :func:`open_backend`; ``resumed`` is its number of stored steps.
    """
    t0 = time.perf_counter()
    sampler = emcee.EnsembleSampler(walkers, ndim, log_prob, vectorize=True, backend=backend,
                                    moves=make_moves(moves))
    history: list[tuple[int, list[float]]] = []
    previous = None
    if resumed:
        state = backend.get_last_sample()
        chain = backend.get_chain()
        if resumed >= 2 * check_every:
            previous = _tau(chain[: resumed - check_every])
    else:
        sampler.random_state = np.random.RandomState(seed).get_state()
        p0 = initial()
        state = emcee.State(p0, random_state=sampler.random_state)
    steps = resumed
    converged = False
    if resumed and resumed >= check_every:
        tau = _tau(backend.get_chain())
        converged = _converged(tau, previous, steps, tau_multiple, tau_rtol)
        history.append((steps, tau.tolist()))
        previous = tau
    evaluations = 0
    while not converged and steps < max_steps:
        n = min(check_every - steps % check_every, max_steps - steps)
        for new_state in sampler.sample(state, iterations=n, store=True):
            state = new_state
            steps += 1
            evaluations += walkers
            if progress is not None and (steps % 10 == 0 or steps == max_steps):
                progress("sampling", steps, max_steps)
        if steps % check_every == 0 or steps == max_steps:
            tau = _tau(backend.get_chain())
            history.append((steps, tau.tolist()))
            converged = _converged(tau, previous, steps, tau_multiple, tau_rtol)
            previous = tau
    if progress is not None:
        progress("sampling", max_steps if converged else steps, max_steps)
    if hasattr(backend, "flush"):
        backend.flush()
    chain = backend.get_chain()
    lp = backend.get_log_prob()
    tau = _tau(chain)
    tau_max = float(np.nanmax(tau)) if np.any(np.isfinite(tau)) else float(steps)
    discard = int(min(math.ceil(BURN_IN_TAUS * tau_max), steps // 2))
    tau_min = float(np.nanmin(tau)) if np.any(np.isfinite(tau)) else 1.0
    thin = max(1, int(0.5 * tau_min))
    samples = chain[discard::thin].reshape(-1, ndim)
    flat_lp = lp[discard::thin].reshape(-1)
    best = np.unravel_index(int(np.argmax(lp)), lp.shape)
    accepted = np.asarray(backend.accepted, dtype=float)
    return Chain(samples=samples, log_prob=flat_lp, map_point=chain[best].copy(), map_log_prob=float(lp[best]),
                 tau=tau, steps=steps, walkers=walkers, discard=discard, thin=thin,
                 acceptance_fraction=float(np.mean(accepted / max(steps, 1))), converged=converged,
                 tau_history=history, resumed_from=resumed, elapsed_s=time.perf_counter() - t0,
                 log_prob_evaluations=evaluations)
