"""The detector-side ("path fluorescence") estimator of Abdellah et al. 2017, with a light-side complement.

Drives :func:`simulator.kernels.path_fluorescence.run_path_chunks` chunk by chunk (per-chunk sums added in chunk
order, so a seed fixes the result at any thread count and batch size) and turns the sums into detected
fluorescence spectra with standard errors. See docs/estimators.md for the equations.

Budget
------
A chunk of ``n`` paths runs ``n // 2`` light-side paths (emission excited by the ballistic beam, by light
scattered once on it, and by light whose second scattering lies within the tube around the beam or behind a
wall reflection) and ``n // 2`` detector-side paths shared equally by the detectors (emission excited by light
scattered at least twice). When the medium does not scatter at any source wavelength the detector-side family
carries nothing, and the whole budget goes to the light side.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..instrument import crop_path_estimates
from ..kernels.bidirectional import G_ON, NW_CONNECTIONS, NW_NONZERO
from ..kernels.path_fluorescence import N_PATH_NEE_WORK, NW_FORWARD_ONLY, run_path_chunks
from ..lower import KernelInputs, emission_distributions, source_indices
from ..result import DetectorSpectrum
from ..runners import PER_CHUNK, Runner
from ..stopping import StoppingRule
from .bidirectional import MIS_BETA, ROULETTE_TAU, nee_geometry
from .driver import Progress, run_kernel

PATH_NOTE = ("estimator 'path_fluorescence' estimates the detected single-event fluorescence only: photons_per_nm "
             "is the fluorescence (elastic light is not estimated), and the ledgers and fluorophore tallies are "
             "empty; run estimator 'forward' for them")

TUBE_MEAN_FREE_PATHS = 1.0
"""Radius of the tube around each beam segment, in mean free paths at the excitation wavelength: a second
excitation vertex inside it is counted from the light side, outside it from the detector side (an exact split of
path space; the radius only moves variance between the two families). The detector-side weight is bounded by
about pi / tube."""
TUBE_MAX_FRACTION = 0.1
"""...and at most this fraction of the medium's smallest inner dimension."""


@dataclass
class PathTally:
    """Per-bin sums and sums of squares of both path families, accumulated in chunk order."""

    n_detectors: int
    n_bins: int
    adjoint_paths: int = 0
    light_paths: int = 0
    chunks: int = 0
    adj_sum: np.ndarray = field(init=False)
    adj_sq: np.ndarray = field(init=False)
    adj_tsq: np.ndarray = field(init=False)
    light_sum: np.ndarray = field(init=False)
    light_sq: np.ndarray = field(init=False)
    light_tsq: np.ndarray = field(init=False)
    work: np.ndarray = field(init=False)
    nee_work: np.ndarray = field(init=False)
    """The light side's NEE connections solved, non-zero, and its escapes into a detector with NEE that NEE cannot
    make (forward weight 1; :mod:`simulator.kernels.path_fluorescence`'s counters)."""
    nee_on: np.ndarray | None = None
    """Per detector, whether the light side makes NEE connections to it (:func:`simulator.planner.nee_policy`)."""
    stopping: dict | None = None

    def __post_init__(self) -> None:
        shape = (self.n_detectors, self.n_bins)
        self.adj_sum, self.adj_sq = np.zeros(shape), np.zeros(shape)
        self.light_sum, self.light_sq = np.zeros(shape), np.zeros(shape)
        self.adj_tsq, self.light_tsq = np.zeros(self.n_detectors), np.zeros(self.n_detectors)
        self.work = np.zeros(2, dtype=np.int64)
        self.nee_work = np.zeros(N_PATH_NEE_WORK, dtype=np.int64)

    def add_chunks(self, raw: tuple, n_adjoint: np.ndarray, n_light: np.ndarray) -> None:
        adj_sum, adj_sq, adj_tsq, light_sum, light_sq, light_tsq, work, nee_work = raw
        for c in range(adj_sum.shape[0]):
            self.adj_sum += adj_sum[c]
            self.adj_sq += adj_sq[c]
            self.adj_tsq += adj_tsq[c]
            self.light_sum += light_sum[c]
            self.light_sq += light_sq[c]
            self.light_tsq += light_tsq[c]
        self.work += work.sum(axis=0)
        self.nee_work += nee_work.sum(axis=0)
        self.adjoint_paths += int(n_adjoint.sum())
        self.light_paths += int(n_light.sum())
        self.chunks += int(adj_sum.shape[0])

    def mean_and_variance(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Detected fluorescence per bin (photons per launched photon), the variance of each bin's estimate, and
        the variance of each detector's band total (from the squares of the paths' own totals: a light-side path
        may add to several bins)."""
        mean = np.zeros((self.n_detectors, self.n_bins))
        var = np.zeros_like(mean)
        total_var = np.zeros(self.n_detectors)
        for s, sq, tsq, n in ((self.adj_sum, self.adj_sq, self.adj_tsq, self.adjoint_paths),
                              (self.light_sum, self.light_sq, self.light_tsq, self.light_paths)):
            if n == 0:
                continue
            m = s / n
            mean += m
            var += np.maximum(sq / n - m * m, 0.0) / max(n - 1, 1)
            mt = s.sum(axis=1) / n
            total_var += np.maximum(tsq / n - mt * mt, 0.0) / max(n - 1, 1)
        return mean, var, total_var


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


def emission_sampling(ki: KernelInputs) -> tuple[np.ndarray, np.ndarray]:
    """Distribution of the detector-side emission bin: the mean of the fluorophores' emission distributions
    weighted by their quantum yields (any distribution that covers every emitting bin is unbiased)."""
    nf, nb = ki.quantum_yield.shape[0], ki.source_cdf.shape[0]
    if nf == 0:
        pdf = np.full(nb, 1.0 / nb)
    else:
        f = emission_distributions(ki)
        pdf = (f * np.maximum(ki.quantum_yield, 1e-300)[:, None]).sum(axis=0)
        pdf = pdf / pdf.sum() if pdf.sum() > 0 else np.full(nb, 1.0 / nb)
    cdf = np.cumsum(pdf)
    cdf /= cdf[-1]
    cdf[-1] = 1.0
    return np.ascontiguousarray(pdf), np.ascontiguousarray(cdf)


def etendue_factors(scene, ki: KernelInputs) -> np.ndarray:
    """E_D n_out^2 / (4 pi n_medium^2) per detector: the étendue (aperture area times projected solid angle of the
    acceptance cone, pi sin^2(theta_c)) in the ambient medium, converted to the medium by n^2 (étendue is
    conserved through refraction) and divided by the 4 pi of isotropic emission."""
    out = []
    for d in scene.face_detectors:
        half = d.acceptance_half_angle_deg
        sin2 = 1.0 if half >= 90 else math.sin(math.radians(half)) ** 2
        face = scene.face_index(d.face)
        if d.aperture_radius_cm is None:
            axis = face >> 1
            a1, a2 = (axis + 1) % 3, (axis + 2) % 3
            area = (ki.outer_hi[a1] - ki.outer_lo[a1]) * (ki.outer_hi[a2] - ki.outer_lo[a2])
        else:
            area = math.pi * d.aperture_radius_cm ** 2
        n_out = ki.n_out[face]
        out.append(area * math.pi * sin2 * n_out ** 2 / (4.0 * math.pi * ki.n_medium ** 2))
    return np.asarray(out, dtype=np.float64)


def tube_radii_cm(ki: KernelInputs, mean_free_paths: float = TUBE_MEAN_FREE_PATHS) -> np.ndarray:
    """Tube radius per wavelength index (see :data:`TUBE_MEAN_FREE_PATHS`; ``mean_free_paths`` inf: the cap)."""
    size = float(np.min(ki.inner_hi - ki.inner_lo))
    cap = TUBE_MAX_FRACTION * size if math.isfinite(size) else math.inf
    with np.errstate(divide="ignore", invalid="ignore"):
        mfp = np.where(ki.mu_t > 0, mean_free_paths / np.maximum(ki.mu_t, 1e-300), math.inf)
    return np.ascontiguousarray(np.minimum(mfp, cap), dtype=np.float64)


def scatters_at_source(ki: KernelInputs) -> bool:
    """Whether the medium scatters at any wavelength the source emits."""
    idx = source_indices(ki)
    return bool(np.any(ki.mu_s[idx] > 0))


def path_error(tally: PathTally, rule: StoppingRule | None) -> float:
    """Relative error of the stopping rule's signal (the path estimator's signal is the fluorescence)."""
    if rule is None or tally.chunks == 0 or tally.n_detectors == 0:
        return math.nan
    mean, var, total_var = tally.mean_and_variance()
    return rule.error(mean, np.sqrt(var), mean.sum(axis=1), np.sqrt(total_var))


def run_path_fluorescence(scene, ki: KernelInputs, *, photons: int, seed: int, chunk_photons: int,
                          threads: int = 1, progress: Progress | None = None,
                          rule: StoppingRule | None = None, runner: Runner | None = None,
                          beta: float = MIS_BETA, tau: float = ROULETTE_TAU,
                          nee: Sequence[bool] | None = None) -> PathTally:
    """Run ``photons`` paths (both families, see the module docstring; fewer under an adaptive ``rule``) and
    return the summed tallies (the stopping record in ``tally.stopping``); the chunks run on ``runner``
    (:mod:`simulator.runners`; default this process's ``threads``).

    The light side's walks at lambda_m make next-event connections to the detectors that estimator
    ``bidirectional`` gives NEE (:func:`simulator.planner.nee_policy`; ``nee`` overrides it per detector, for
    tests), with its power heuristic (``beta``) and connection roulette (``tau``)."""
    nd, nb = ki.det_face.shape[0], ki.source_cdf.shape[0]
    pdf, cdf = emission_sampling(ki)
    etendue = etendue_factors(scene, ki)
    tube = tube_radii_cm(ki)
    detector_side = scatters_at_source(ki) and nd > 0
    tally = PathTally(n_detectors=nd, n_bins=nb)
    geo = nee_geometry(scene, ki, nee)
    tally.nee_on = geo[:, G_ON] != 0.0

    def split(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Detector-side and light-side paths of each chunk (see the module docstring's budget)."""
        if detector_side:
            n_adj = np.maximum(n // 2 // nd, 1)
            return n_adj, np.maximum(n - n_adj * nd, 0)
        return np.zeros_like(n), n.copy()

    tally.stopping = run_kernel(runner, run_path_chunks, (ki, PER_CHUNK, PER_CHUNK, PER_CHUNK, pdf, cdf, etendue, tube,
                                                              geo, float(beta), float(tau)),
                                seed=seed, per_chunk=split,
                                add=lambda raw, part, a: tally.add_chunks(raw, a[0][part], a[1][part]),
                                photons=photons, chunk_photons=chunk_photons, threads=threads,
                                max_batch=64 * threads, error=lambda: path_error(tally, rule), rule=rule,
                                progress=progress)
    return tally


def run(scene, ki: KernelInputs, **kw) -> PathTally:
    """The registry's entry (:data:`simulator.estimators.ESTIMATORS`): :func:`run_path_fluorescence`."""
    return run_path_fluorescence(scene, ki, **kw)


def result_fields(scene, ki: KernelInputs, tally: PathTally) -> dict:
    """The :class:`~simulator.result.SimulationResult` fields of a path tally: detector spectra (fluorescence
    only), the paths as ``photons``; no ledgers or fluorophore tallies (see :data:`PATH_NOTE`)."""
    paths = tally.adjoint_paths * ki.det_face.shape[0] + tally.light_paths
    out = {"ledger": {}, "ledger_stderr": {}, "energy_ledger": {}, "energy_ledger_stderr": {},
           "detectors": detectors(scene, ki, tally),
           "fluorophores": {},
           "work": {"detector_side_paths_per_detector": float(tally.adjoint_paths),
                    "light_side_paths": float(tally.light_paths),
                    "collisions_per_path": float(tally.work.sum() / max(paths, 1))},
           "warnings": [PATH_NOTE], "photons": paths, "chunks": tally.chunks}
    if tally.nee_on is not None and tally.nee_on.any():
        # only where some detector gets NEE: the others' results are unchanged
        out["work"].update({"light_side_nee_connections": float(tally.nee_work[NW_CONNECTIONS]),
                            "light_side_nee_nonzero": float(tally.nee_work[NW_NONZERO]),
                            "light_side_forward_only_hits": float(tally.nee_work[NW_FORWARD_ONLY])})
    return out


def detectors(scene, ki: KernelInputs, tally: PathTally, bins: slice | None = None) -> dict[str, DetectorSpectrum]:
    """The face detectors' detected-fluorescence spectra of a path tally on ``scene``'s grid (``bins``: see
    :func:`simulator.estimators.forward.detectors`; the band totals are unchanged, as the scene's grid holds all
    the fluorescence)."""
    mean, var, total_var = tally.mean_and_variance()
    mean, var = crop_path_estimates(mean, var, bins)
    grid = scene.spectral_grid
    return path_detector_spectra(mean, var, total_var, [d.name for d in scene.face_detectors], grid.centres_nm,
                                 grid.step_nm)
