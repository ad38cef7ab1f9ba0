"""Simulation results: tallies summed in chunk order, and their public (JSON) form with standard errors.

Standard errors
---------------
The forward estimator is analog: every photon ends in exactly one ledger category and adds at most one count to
a detector bin, so counts are multinomial and the standard error of a fraction ``p = k / N`` is
``sqrt(p (1 - p) / (N - 1))`` (at ``k = 0`` it is reported as 0: no count was seen). Energy fractions are ratios of
per-photon sums, ``R = sum(x) / sum(e0)`` (``e0`` the launched photon energy), with the delta-method error
``sqrt(sum((x - R e0)^2)) / sum(e0)`` (exact for a line source, where ``e0`` is constant).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from .camera import CameraResult
from .checks import Checks
from .planner import Plan
from .stopping import Stopping
from .kernels import transport as tk
from .kernels.camera import add_camera_events

LEDGER_KEYS = ("R_specular", "R_diffuse", "T_unscattered", "T_diffuse", "escaped_other", "absorbed", "truncated")
"""Photon fates in kernel order; with ``roulette`` (0 on the analog kernel; measured, zero in expectation, on the
weighted elastic kernel, simulator/kernels/elastic.py) they sum to 1."""


class DetectorSpectrum(BaseModel):
    """Spectral photon distribution at one detector, per launched photon."""

    model_config = ConfigDict(extra="forbid")

    wavelength_nm: list[float]
    photons_per_nm: list[float]
    photons_per_nm_stderr: list[float]
    fluorescence_photons_per_nm: list[float]
    fluorescence_photons_per_nm_stderr: list[float]
    total: float
    """Band-integrated detected photons per launched photon."""
    total_stderr: float
    fluorescence_total: float
    fluorescence_total_stderr: float
    fluorescence_by_fluorophore: dict[str, list[float]] = {}
    """Detected fluorescence per nm by the fluorophore that emitted it last (photons/nm per launched photon)."""
    recorded_photons_per_nm: list[float] | None = Field(None, exclude_if=lambda v: v is None)
    """What the instrument records at each monochromator setting (bin centre): the spectrum through the detector's
    emission slit function and responsivity (simulator/instrument.py); only for detectors with a bandpass or a
    responsivity (left out of the JSON otherwise)."""
    recorded_photons_per_nm_stderr: list[float] | None = Field(None, exclude_if=lambda v: v is None)


class FluorophoreTally(BaseModel):
    """Absorption and emission events of one fluorophore, per launched photon."""

    model_config = ConfigDict(extra="forbid")

    absorbed: float
    absorbed_stderr: float
    emitted: float
    emitted_stderr: float


class Provenance(BaseModel):
    """What fixes the result: the scene hash, seed, photons and chunking, and the code versions."""

    model_config = ConfigDict(extra="forbid")

    seed: int
    photons: int
    chunks: int
    chunk_photons: int
    estimator: str
    version: str
    numba_version: str
    numpy_version: str
    scene_sha256: str
    threads: int
    runner: str = "local"
    """Where the chunks ran: ``"local"`` or ``"dask:ADDRESS (N workers, T threads)"`` (:mod:`simulator.runners`)."""
    records: list[dict] = []
    """Spectra-database records (id, version, role, variant, measured range, licence) the scene used."""


class SimulationResult(BaseModel):
    """The result of :func:`simulator.simulate`; ``model_dump_json()`` is what the CLI writes."""

    model_config = ConfigDict(extra="forbid")

    ledger: dict[str, float]
    ledger_stderr: dict[str, float]
    energy_ledger: dict[str, float]
    energy_ledger_stderr: dict[str, float]
    detectors: dict[str, DetectorSpectrum]
    fluorophores: dict[str, FluorophoreTally]
    work: dict[str, float]
    warnings: list[str]
    provenance: Provenance
    elapsed_s: float
    checks: Checks | None = None
    """Energy-conservation and spectral-agreement checks (:mod:`simulator.checks`)."""
    cameras: dict[str, CameraResult] = {}
    """Camera images (:mod:`simulator.camera`): the summary is in the JSON dump, the image arrays are not."""
    plan: Plan | None = None
    """Which physics the run modelled and what it left out (:mod:`simulator.planner`)."""
    stopping: Stopping | None = None
    """How the run ended: photons used, the target signal's relative error, why (:mod:`simulator.stopping`)."""

    def reproducible_json(self) -> str:
        """The JSON of what the scene and seed fix (sorted keys): the dump less the wall times, the thread count and
        the runner, on which the result does not depend (README "Reproducibility")."""
        d = json.loads(self.model_dump_json())
        d.pop("elapsed_s")
        if d.get("stopping"):
            d["stopping"].pop("elapsed_s")
        d["provenance"].pop("threads")
        d["provenance"].pop("runner")
        return json.dumps(d, sort_keys=True)


@dataclass
class Tally:
    """Raw forward-estimator tallies, accumulated chunk by chunk in chunk order (bit-reproducible)."""

    n_detectors: int
    n_bins: int
    n_fluorophores: int
    camera_cells: int = 0
    """Cells (pixels x bands, all cameras) of the camera images; ``cam_image`` holds 2 counts per cell."""
    photons: int = 0
    chunks: int = 0
    fates: np.ndarray = field(init=False)
    energy: np.ndarray = field(init=False)
    energy_sq: np.ndarray = field(init=False)
    energy_xy: np.ndarray = field(init=False)
    launched: np.ndarray = field(init=False)
    det_count: np.ndarray = field(init=False)
    det_fluor: np.ndarray = field(init=False)
    fl_abs: np.ndarray = field(init=False)
    fl_emit: np.ndarray = field(init=False)
    fl_sq: np.ndarray = field(init=False)
    work: np.ndarray = field(init=False)
    stopping: dict | None = None
    cam_image: np.ndarray = field(init=False)
    """Camera counts by code ``2 * cell + fluoresced`` (int64, ``2 * camera_cells``)."""

    def __post_init__(self) -> None:
        nd, nb, nf = self.n_detectors, self.n_bins, self.n_fluorophores
        self.fates = np.zeros(tk.N_FATES + 1, dtype=np.int64)
        self.energy = np.zeros(tk.N_ENERGY)
        self.energy_sq = np.zeros(tk.N_ENERGY)
        self.energy_xy = np.zeros(tk.N_ENERGY)
        self.launched = np.zeros(2)
        self.det_count = np.zeros((nd, nb), dtype=np.int64)
        self.det_fluor = np.zeros((nd, max(nf, 1), nb), dtype=np.int64)
        self.fl_abs = np.zeros(nf, dtype=np.int64)
        self.fl_emit = np.zeros(nf, dtype=np.int64)
        self.fl_sq = np.zeros((2, nf), dtype=np.int64)
        self.work = np.zeros(tk.N_WORK, dtype=np.int64)
        self.cam_image = np.zeros(2 * self.camera_cells, dtype=np.int64)

    @property
    def truncated(self) -> int:
        """Photons ended as truncated (work bounds)."""
        return int(self.fates[tk.TRUNCATED])

    def add_chunks(self, raw: tuple, n_photons: np.ndarray) -> None:
        """Add the per-chunk output of :func:`~simulator.kernels.transport.run_chunks`.

        Integer tallies are exact in any order and are summed at once; float tallies are added one chunk at a
        time, in chunk order, so that their rounding does not depend on how chunks were batched.
        """
        fates, energy, energy_sq, energy_xy, launched, det_count, det_fluor, fl_abs, fl_emit, fl_sq, work = raw[:11]
        if self.camera_cells:
            add_camera_events(self.cam_image, raw[11], raw[12])
        for total, part in ((self.fates, fates), (self.det_count, det_count), (self.det_fluor, det_fluor),
                            (self.fl_abs, fl_abs), (self.fl_emit, fl_emit), (self.fl_sq, fl_sq),
                            (self.work, work)):
            total += part.sum(axis=0)
        for c in range(fates.shape[0]):
            self.energy += energy[c]
            self.energy_sq += energy_sq[c]
            self.energy_xy += energy_xy[c]
            self.launched += launched[c]
        self.photons += int(np.sum(n_photons))
        self.chunks += int(fates.shape[0])


def binomial_stderr(counts: np.ndarray, n: int) -> np.ndarray:
    """Standard error of the fraction ``counts / n`` of independent Bernoulli trials."""
    p = np.asarray(counts, dtype=float) / n
    return np.sqrt(np.maximum(p * (1.0 - p), 0.0) / max(n - 1, 1))


def mean_stderr(total: np.ndarray, total_sq: np.ndarray, n: int) -> np.ndarray:
    """Standard error of the mean of ``n`` per-photon values given their sum and sum of squares."""
    mean = np.asarray(total, dtype=float) / n
    var = np.maximum(np.asarray(total_sq, dtype=float) / n - mean * mean, 0.0) * n / max(n - 1, 1)
    return np.sqrt(var / n)


def energy_fractions(energy: np.ndarray, energy_sq: np.ndarray, energy_xy: np.ndarray, launched: np.ndarray,
                     n: int) -> tuple[np.ndarray, np.ndarray]:
    """Energy fractions ``R = sum(x) / sum(e0)`` of ``n`` photons and their standard errors, from the per-photon
    sums of ``x``, ``x^2`` and ``x e0`` and ``launched = (sum(e0), sum(e0^2))``: the delta method for a ratio of
    sums, Var(R) = sum((x - R e0)^2) / (sum e0)^2, with the n / (n - 1) correction."""
    sy, syy = launched
    ratio = energy / sy
    resid = np.maximum(energy_sq - 2.0 * ratio * energy_xy + ratio * ratio * syy, 0.0)
    return ratio, np.sqrt(resid * n / max(n - 1, 1)) / sy


def ledgers(t: Tally) -> tuple[dict, dict, dict, dict]:
    """Photon and energy ledgers with standard errors."""
    n = t.photons
    frac = t.fates[: tk.N_FATES] / n
    err = binomial_stderr(t.fates[: tk.N_FATES], n)
    ledger = {k: float(v) for k, v in zip(LEDGER_KEYS, frac)}
    ledger_se = {k: float(v) for k, v in zip(LEDGER_KEYS, err)}
    ledger["roulette"] = 0.0
    ledger_se["roulette"] = 0.0
    ledger["fluorescence_escaped"] = float(t.fates[tk.N_FATES] / n)
    ledger_se["fluorescence_escaped"] = float(binomial_stderr(t.fates[tk.N_FATES], n))

    ratio, eerr = energy_fractions(t.energy, t.energy_sq, t.energy_xy, t.launched, n)
    names = (*LEDGER_KEYS, "stokes_loss", "fluorescence_escaped")
    energy = {k: float(v) for k, v in zip(names, ratio)}
    energy_se = {k: float(v) for k, v in zip(names, eerr)}
    energy["roulette"] = 0.0
    energy_se["roulette"] = 0.0
    return ledger, ledger_se, energy, energy_se


def detector_spectra(t: Tally, names: list[str], centres_nm: np.ndarray, step_nm: float,
                     fluorophores: list[str] = ()) -> dict:
    """Per-detector spectra in photons per nm per launched photon."""
    n = t.photons
    out = {}
    for k, name in enumerate(names):
        c = t.det_count[k]
        f = t.det_fluor[k].sum(axis=0)
        out[name] = DetectorSpectrum(
            wavelength_nm=[float(x) for x in centres_nm],
            photons_per_nm=(c / n / step_nm).tolist(),
            photons_per_nm_stderr=(binomial_stderr(c, n) / step_nm).tolist(),
            fluorescence_photons_per_nm=(f / n / step_nm).tolist(),
            fluorescence_photons_per_nm_stderr=(binomial_stderr(f, n) / step_nm).tolist(),
            total=float(c.sum() / n),
            total_stderr=float(binomial_stderr(c.sum(), n)),
            fluorescence_total=float(f.sum() / n),
            fluorescence_total_stderr=float(binomial_stderr(f.sum(), n)),
            fluorescence_by_fluorophore={fl: (t.det_fluor[k, i] / n / step_nm).tolist()
                                         for i, fl in enumerate(fluorophores)} if len(fluorophores) > 1 else {},
        )
    return out


def path_detector_spectra(mean: np.ndarray, var: np.ndarray, total_var: np.ndarray, names: list[str],
                          centres_nm: np.ndarray, step_nm: float) -> dict:
    """Per-detector spectra of the path-fluorescence estimator (its estimates are weighted means: the standard
    error of each bin, and of the band total, is the sample standard deviation of its paths over sqrt(N)).

    The estimator estimates fluorescence only, so ``photons_per_nm`` equals ``fluorescence_photons_per_nm``."""
    out = {}
    for k, name in enumerate(names):
        per_nm = (mean[k] / step_nm).tolist()
        se = (np.sqrt(var[k]) / step_nm).tolist()
        total = float(mean[k].sum())
        total_se = float(np.sqrt(total_var[k]))
        out[name] = DetectorSpectrum(
            wavelength_nm=[float(x) for x in centres_nm], photons_per_nm=per_nm, photons_per_nm_stderr=se,
            fluorescence_photons_per_nm=per_nm, fluorescence_photons_per_nm_stderr=se, total=total,
            total_stderr=total_se, fluorescence_total=total, fluorescence_total_stderr=total_se)
    return out


def fluorophore_tallies(t: Tally, names: list[str]) -> dict:
    """Absorption and emission events per launched photon, per fluorophore."""
    n = t.photons
    out = {}
    for i, name in enumerate(names):
        out[name] = FluorophoreTally(
            absorbed=float(t.fl_abs[i] / n),
            absorbed_stderr=float(mean_stderr(t.fl_abs[i], t.fl_sq[0, i], n)),
            emitted=float(t.fl_emit[i] / n),
            emitted_stderr=float(mean_stderr(t.fl_emit[i], t.fl_sq[1, i], n)),
        )
    return out


def work_per_photon(t: Tally) -> dict[str, float]:
    """Mean interactions, scatterings and interface events per launched photon."""
    n = t.photons
    return {
        "interactions_per_photon": float(t.work[tk.W_INTERACTIONS] / n),
        "scatterings_per_photon": float(t.work[tk.W_SCATTERINGS] / n),
        "interface_events_per_photon": float(t.work[tk.W_INTERFACES] / n),
    }
