"""The forward estimator on the analog kernel: drives the chunk-parallel kernel, accumulates tallies, and turns
them into ledgers, detector spectra and fluorophore tallies with standard errors.

Standard errors: every photon ends in exactly one ledger category and adds at most one count to a detector bin,
so counts are multinomial and the standard error of a fraction ``p = k / N`` is ``sqrt(p (1 - p) / (N - 1))`` (at
``k = 0`` it is reported as 0: no count was seen). Energy fractions are ratios of per-photon sums,
``R = sum(x) / sum(e0)`` (``e0`` the launched photon energy), with the delta-method error
``sqrt(sum((x - R e0)^2)) / sum(e0)`` (exact for a line source, where ``e0`` is constant).

Chunks are run in batches (so progress can be reported and a run cancelled between batches); the kernel's
per-chunk tallies are added in chunk order, so the result does not depend on the batch size or thread count.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..camera import camera_results
from ..instrument import crop_tally
from ..kernels import codes as kc
from ..kernels.camera import add_camera_events
from ..kernels.transport import forward_kernel
from ..lower import KernelInputs
from ..result import LEDGER_KEYS, DetectorSpectrum, FluorophoreTally, FrequencyDomain
from ..runners import Runner
from ..stats import add_rows_in_order, binomial_stderr, energy_fractions, mean_stderr
from ..stopping import StoppingRule
from ..timeresolved import convolve, frequency_domain, gaussian_irf, measured_irf
from .driver import BATCH_SECONDS, MAX_BATCH_BYTES, Progress, run_photon_chunks, truncation_warnings

__all__ = ["BATCH_SECONDS", "MAX_BATCH_BYTES", "Progress", "Tally", "result_fields", "run", "run_forward"]


@dataclass
class Tally:
    """Raw forward-estimator tallies, accumulated chunk by chunk in chunk order (bit-reproducible)."""

    n_detectors: int
    n_bins: int
    n_fluorophores: int
    camera_cells: int = 0
    """Cells (pixels x bands, all cameras) of the camera images; ``cam_image`` holds 2 counts per cell."""
    raman: bool = False
    """Whether the solvent's Raman scattering was modelled (adds the Raman ledger entries and detector fields)."""
    time_bins: int = 0
    """Time bins of all detectors' time gates (``det_time`` holds 2 counts per bin: all, fluorescence)."""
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
    det_raman: np.ndarray = field(init=False)
    """Detections whose last inelastic event was a Raman scattering (nd, nb)."""
    det_time: np.ndarray = field(init=False)
    """Detected photons per time bin (int64, ``(time_bins, 2)``: all, fluorescence)."""
    t_gated: np.ndarray = field(init=False)
    """Packets ended by ``max_time_ns``: count, energy sum, square and product with the launched energy."""

    def __post_init__(self) -> None:
        nd, nb, nf = self.n_detectors, self.n_bins, self.n_fluorophores
        self.fates = np.zeros(kc.N_FATES + 2, dtype=np.int64)
        self.energy = np.zeros(kc.N_ENERGY)
        self.energy_sq = np.zeros(kc.N_ENERGY)
        self.energy_xy = np.zeros(kc.N_ENERGY)
        self.launched = np.zeros(2)
        self.det_count = np.zeros((nd, nb), dtype=np.int64)
        self.det_fluor = np.zeros((nd, max(nf, 1), nb), dtype=np.int64)
        self.fl_abs = np.zeros(nf, dtype=np.int64)
        self.fl_emit = np.zeros(nf, dtype=np.int64)
        self.fl_sq = np.zeros((2, nf), dtype=np.int64)
        self.work = np.zeros(kc.N_WORK, dtype=np.int64)
        self.cam_image = np.zeros(2 * self.camera_cells, dtype=np.int64)
        self.det_raman = np.zeros((nd, nb), dtype=np.int64)
        self.det_time = np.zeros((self.time_bins, 2), dtype=np.int64)
        self.t_gated = np.zeros(kc.N_TIME_GATED)

    @property
    def truncated(self) -> int:
        """Photons ended as truncated (work bounds)."""
        return int(self.fates[kc.TRUNCATED])

    def add_chunks(self, raw: tuple, n_photons: np.ndarray) -> None:
        """Add the per-chunk output of :func:`~simulator.kernels.transport.run_chunks`.

        Integer tallies are exact in any order and are summed at once (the GPU kernel gives them already summed
        over its chunks: one row); float tallies are added one chunk at a time, in chunk order
        (``np.add.accumulate`` adds strictly in sequence), so that their rounding does not depend on how chunks
        were batched.
        """
        fates, energy, energy_sq, energy_xy, launched, det_count, det_fluor, fl_abs, fl_emit, fl_sq, work = raw[:11]
        if self.camera_cells:
            add_camera_events(self.cam_image, raw[11], raw[12])
        if raw[13].size:
            self.det_raman += raw[13].sum(axis=0)
        for total, part in ((self.fates, fates), (self.det_count, det_count), (self.det_fluor, det_fluor),
                            (self.fl_abs, fl_abs), (self.fl_emit, fl_emit), (self.fl_sq, fl_sq),
                            (self.work, work)):
            total += part.sum(axis=0)
        float_rows = [(self.energy, energy), (self.energy_sq, energy_sq), (self.energy_xy, energy_xy),
                      (self.launched, launched)]
        if len(raw) > 14:  # the CPU kernel's photon-time tallies (the GPU kernel has none)
            if self.time_bins:
                self.det_time += raw[14].sum(axis=0)
            float_rows.append((self.t_gated, raw[15]))
        for total, rows in float_rows:
            add_rows_in_order(total, rows)
        self.photons += int(np.sum(n_photons))
        self.chunks += int(launched.shape[0])




def forward_error(tally: Tally, rule: StoppingRule | None) -> float:
    """Relative error of the stopping rule's signal (binomial errors of the detector counts)."""
    if rule is None or tally.photons == 0 or tally.n_detectors == 0:
        return math.nan
    counts = tally.det_fluor.sum(axis=1) if rule.fluorescence else tally.det_count
    n = tally.photons
    total = counts.sum(axis=1)
    return rule.error(counts / n, binomial_stderr(counts, n), total / n, binomial_stderr(total, n))


def run_forward(ki: KernelInputs, *, photons: int, seed: int, chunk_photons: int, threads: int = 1,
                batch_chunks: int | None = None, progress: Progress | None = None,
                rule: StoppingRule | None = None, runner: Runner | None = None) -> Tally:
    """Trace ``photons`` photons of the lowered scene ``ki`` (or fewer: see ``rule``) and return the summed tallies.

    Parameters
    ----------
    ki : KernelInputs
        Lowered scene.
    photons, seed, chunk_photons : int
        Run size (the cap of an adaptive run), scene seed and chunk size (see :mod:`simulator.seeding`).
    threads : int
        Numba threads in use. Batches start at four chunks per thread and grow (up to 64 per thread, and within
        ``MAX_BATCH_BYTES``) to last about a second: more chunks per call balance the threads better
        (numba splits a ``prange`` statically). The batch size does not change the result.
    batch_chunks : int, optional
        A fixed number of chunks per kernel call instead (tests use it to show that it does not matter).
    progress : callable, optional
        ``progress(done, total)`` after each batch.
    rule : StoppingRule, optional
        Adaptive stopping (:mod:`simulator.stopping`); the record is left in ``tally.stopping``.
    runner : Runner, optional
        Where the chunks run (:mod:`simulator.runners`; default this process's ``threads``).
    """
    cells = int(sum(int(np.prod(s)) for s in ki.cam_shape))
    time_bins = int(ki.det_t_rows.sum()) if ki.time_on else 0
    tally = Tally(n_detectors=ki.det_face.shape[0], n_bins=ki.source_cdf.shape[0],
                  n_fluorophores=ki.quantum_yield.shape[0], camera_cells=cells, time_bins=time_bins,
                  raman=bool(ki.solvent_on and np.any(ki.raman_mu > 0)))
    bytes_per_chunk = (16 * max(1, ki.det_face.shape[0]) * ki.source_cdf.shape[0] + 1024
                       + 8 * chunk_photons * ki.cam_pos.shape[0] + 16 * time_bins)
    # a scene runs the variant compiled without the code of the features it does not use (a faster first
    # compilation and, for photon time without the other features, faster transport; the same tallies)
    kernel = forward_kernel(ki)
    run_photon_chunks(kernel, ki, tally, photons=photons, seed=seed, chunk_photons=chunk_photons,
                      threads=threads, bytes_per_chunk=bytes_per_chunk, error=lambda: forward_error(tally, rule),
                      rule=rule, batch_chunks=batch_chunks, progress=progress, runner=runner)
    return tally


def ledgers(t: Tally) -> tuple[dict, dict, dict, dict]:
    """Photon and energy ledgers with standard errors."""
    n = t.photons
    frac = t.fates[: kc.N_FATES] / n
    err = binomial_stderr(t.fates[: kc.N_FATES], n)
    ledger = {k: float(v) for k, v in zip(LEDGER_KEYS, frac, strict=True)}
    ledger_se = {k: float(v) for k, v in zip(LEDGER_KEYS, err, strict=True)}
    ledger["roulette"] = 0.0
    ledger_se["roulette"] = 0.0
    ledger["fluorescence_escaped"] = float(t.fates[kc.N_FATES] / n)
    ledger_se["fluorescence_escaped"] = float(binomial_stderr(t.fates[kc.N_FATES], n))

    if t.raman:
        # photons that escaped after a Raman scattering (a subset of the escape fates, as fluorescence_escaped)
        ledger["raman_escaped"] = float(t.fates[kc.RAMAN_ESCAPED] / n)
        ledger_se["raman_escaped"] = float(binomial_stderr(t.fates[kc.RAMAN_ESCAPED], n))

    ratio, eerr = energy_fractions(t.energy, t.energy_sq, t.energy_xy, t.launched, n)
    names = (*LEDGER_KEYS, "stokes_loss", "fluorescence_escaped", "raman_loss")
    energy = {k: float(v) for k, v in zip(names, ratio, strict=True)}
    energy_se = {k: float(v) for k, v in zip(names, eerr, strict=True)}
    if not t.raman:
        energy.pop("raman_loss")
        energy_se.pop("raman_loss")
    energy["roulette"] = 0.0
    energy_se["roulette"] = 0.0
    return ledger, ledger_se, energy, energy_se


def add_time_gated(t: Tally, ledger: dict, ledger_se: dict, energy: dict, energy_se: dict) -> None:
    """Add the ``time_gated`` entries (packets ended by ``max_time_ns``) to the ledgers, in place."""
    n = t.photons
    g = t.t_gated
    key = kc.TIME_GATED_KEY
    ledger[key] = float(g[kc.T_COUNT] / n)
    ledger_se[key] = float(binomial_stderr(g[kc.T_COUNT], n))
    ratio, err = energy_fractions(g[kc.T_ENERGY:kc.T_ENERGY + 1], g[kc.T_ENERGY_SQ:kc.T_ENERGY_SQ + 1],
                                  g[kc.T_ENERGY_XY:kc.T_ENERGY_XY + 1], t.launched, n)
    energy[key] = float(ratio[0])
    energy_se[key] = float(err[0])


def time_resolved(scene, ki: KernelInputs, t: Tally) -> dict[str, dict]:
    """The time-resolved fields of each face detector with a time gate (by name): histograms per launched photon
    with binomial errors, the instrument-response convolutions and the frequency-domain results."""
    n = t.photons
    out: dict[str, dict] = {}
    for k, d in enumerate(scene.face_detectors):
        gate = d.time_gate_ns
        if gate is None:
            continue
        lo = int(ki.det_t_offset[k])
        counts = t.det_time[lo: lo + gate.n_bins]
        centres = gate.centres_ns
        f: dict = {"time_ns": centres.tolist()}
        for col, name in ((0, "time_photons"), (1, "time_fluorescence_photons")):
            c = counts[:, col]
            f[name] = (c / n).tolist()
            f[name + "_stderr"] = binomial_stderr(c, n).tolist()
        irf = None
        if d.irf_fwhm_ns is not None:
            irf = gaussian_irf(d.irf_fwhm_ns, gate.step)
        elif d.irf is not None:
            irf = measured_irf(d.irf.time_ns, d.irf.counts, gate.step)
        if irf is not None:
            for name in ("time_photons", "time_fluorescence_photons"):
                v, e = convolve(np.asarray(f[name]), np.asarray(f[name + "_stderr"]), *irf)
                f[name + "_irf"] = v.tolist()
                f[name + "_irf_stderr"] = e.tolist()
        if d.time_bands_nm is not None:
            # the band blocks follow the detector's bins: (bands, bins, 2)
            nb = gate.n_bins
            blocks = t.det_time[lo + nb: lo + nb * (1 + len(d.time_bands_nm))].reshape(len(d.time_bands_nm), nb, 2)
            f["time_band_nm"] = [tuple(b) for b in d.time_bands_nm]
            for col, name in ((0, "time_band_photons"), (1, "time_band_fluorescence_photons")):
                c = blocks[:, :, col]
                f[name] = (c / n).tolist()
                f[name + "_stderr"] = binomial_stderr(c, n).tolist()
        if d.modulation_mhz is not None:
            total = frequency_domain(centres, counts[:, 0], d.modulation_mhz)
            fluo = frequency_domain(centres, counts[:, 1], d.modulation_mhz)
            f["frequency_domain"] = FrequencyDomain(
                modulation_mhz=list(d.modulation_mhz), **total, **{"fluorescence_" + k: v for k, v in fluo.items()})
        out[d.name] = f
    return out


def detector_spectra(t: Tally, names: list[str], centres_nm: np.ndarray, step_nm: float,
                     fluorophores: Sequence[str] = ()) -> dict:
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
        if t.raman:
            r = t.det_raman[k]
            out[name].raman_photons_per_nm = (r / n / step_nm).tolist()
            out[name].raman_photons_per_nm_stderr = (binomial_stderr(r, n) / step_nm).tolist()
            out[name].raman_total = float(r.sum() / n)
            out[name].raman_total_stderr = float(binomial_stderr(r.sum(), n))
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
        "interactions_per_photon": float(t.work[kc.W_INTERACTIONS] / n),
        "scatterings_per_photon": float(t.work[kc.W_SCATTERINGS] / n),
        "interface_events_per_photon": float(t.work[kc.W_INTERFACES] / n),
    }


def run(scene, ki: KernelInputs, **kw) -> Tally:
    """The registry's entry (:data:`simulator.estimators.ESTIMATORS`): :func:`run_forward` of the lowered scene."""
    return run_forward(ki, **kw)


def result_fields(scene, ki: KernelInputs, tally: Tally) -> dict:
    """The :class:`~simulator.result.SimulationResult` fields of an analog forward tally (and ``photons``,
    ``chunks`` for the provenance, ``warnings`` of the estimator's own)."""
    fluorophores = [f.name for f in scene.medium.fluorophores]
    ledger, ledger_se, energy, energy_se = ledgers(tally)
    if scene.max_time_ns is not None:
        add_time_gated(tally, ledger, ledger_se, energy, energy_se)
    return {"ledger": ledger, "ledger_stderr": ledger_se, "energy_ledger": energy, "energy_ledger_stderr": energy_se,
            "detectors": detectors(scene, ki, tally),
            "fluorophores": fluorophore_tallies(tally, fluorophores), "work": work_per_photon(tally),
            "warnings": truncation_warnings(scene, tally), "cameras": camera_results(scene, ki, tally),
            "photons": tally.photons, "chunks": tally.chunks}


def detectors(scene, ki: KernelInputs, tally: Tally, bins: slice | None = None) -> dict[str, DetectorSpectrum]:
    """The face detectors' spectra of an analog tally on ``scene``'s grid; ``bins``: the run-grid bins that are
    the scene's own when the run grid was widened (:func:`simulator.instrument.run_scene`)."""
    grid = scene.spectral_grid
    out = detector_spectra(crop_tally(tally, bins), [d.name for d in scene.face_detectors], grid.centres_nm,
                           grid.step_nm, [f.name for f in scene.medium.fluorophores])
    if tally.time_bins:
        for name, fields in time_resolved(scene, ki, tally).items():
            out[name] = out[name].model_copy(update=fields)
    return out
