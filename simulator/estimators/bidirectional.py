"""The bidirectional estimator (``estimator: "bidirectional"``): the forward walk with next-event estimation to
every face detector's aperture and every camera's lens from every scattering and emission, combined with the
walk's own escapes and lens hits by multiple importance sampling (:mod:`simulator.kernels.bidirectional`;
docs/estimators.md).

Ledgers and fluorophore tallies are the walk's analog counts (:mod:`.forward`'s, with its errors); the face
detectors' spectra are the MIS estimates. Each photon adds one value per detector and bin (the sum of its NEE
estimates and its weighted escape there), so a bin's estimate is the mean of ``N`` independent per-photon values
and its standard error ``sqrt((S2/N - (S/N)^2) / (N - 1))`` from the sum and the sum of the squares of those
values; band totals use the squares of each photon's own band total (a photon reaches several bins: its
excitation's and its emission's). Float sums are added chunk by chunk in chunk order, so a seed fixes the result
at any thread count and batch size.

Cameras: the image is the sum of the MIS-weighted light-traced connections and lens hits, in expected photons per
cell, with :mod:`.light_tracing`'s per-chunk standard errors (its tally is this one's base), and the same result
fields (``estimator`` "bidirectional").

Which detectors get NEE is decided once per run from their étendue (:func:`simulator.planner.nee_policy`,
reported in ``result.plan``); the others count forward escapes with weight 1, as the forward estimator does.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..camera import camera_results_from_image, image_groupings
from ..kernels import bidirectional as kb
from ..kernels.bidirectional import N_MIS, N_NEE_WORK, NW_CONNECTIONS, NW_NONZERO, run_chunks, run_chunks_faces
from ..lower import KernelInputs
from ..planner import aperture_area_cm2, nee_policy
from ..result import DetectorSpectrum
from ..runners import PER_CHUNK, Runner
from ..stats import add_rows_in_order, mean_stderr
from ..stopping import StoppingRule
from . import forward
from .driver import MAX_BATCH_BYTES, Progress, run_kernel
from .light_tracing import Grouping, LightTally

MIS_BETA = 2.0
"""Exponent of the power heuristic (Veach 1997, sec. 9.2.4: beta = 2 is his recommendation; 1 would be the
balance heuristic). With beta = 2 the strategy whose density is much the larger takes nearly all the weight, so
a forward escape that NEE makes far more likely adds nearly nothing, and vice versa."""
ROULETTE_TAU = 0.05
"""The connection roulette's threshold (:func:`simulator.kernels.bidirectional.roulette_survival`): a vertex whose
least attenuation to a detector's inner plane is below this connects with probability (attenuation / tau)."""


@dataclass
class BidirectionalTally(LightTally):
    """A forward tally (the walk's ledgers, fluorophore tallies and analog detector counts) plus the MIS detector
    estimates: per-photon sums and sums of squares per detector and bin, of all light and of the fluorescence; and
    (its base :class:`~simulator.estimators.light_tracing.LightTally`) the cameras' MIS images."""

    det_w: np.ndarray = field(init=False)
    det_w2: np.ndarray = field(init=False)
    det_fluor_w: np.ndarray = field(init=False)
    det_fluor_w2: np.ndarray = field(init=False)
    tot_sq: np.ndarray = field(init=False)
    """Squares of each photon's band totals per detector (nd, 2: all light, fluorescence)."""
    by_emitter: np.ndarray = field(init=False)
    """Fluorescence by last emitter (nd, nf, nb)."""
    mis: np.ndarray = field(init=False)
    """Weighted sums by strategy (nd, 3): NEE, forward escapes NEE could make, forward escapes it could not."""
    nee_work: np.ndarray = field(init=False)
    cam_mis: np.ndarray = field(init=False)
    """The cameras' weighted sums by strategy (nc, 3), as ``mis``."""
    n_cameras: int = 0
    nee_on: np.ndarray | None = None
    """Per detector, whether it gets NEE; the kernel leaves the MIS sums of the others at 0 (every path of theirs
    has weight 1) and :meth:`add_chunks` adds their analog counts instead, exact in floats."""

    def __post_init__(self) -> None:
        super().__post_init__()
        nd, nb = self.n_detectors, self.n_bins
        self.det_w, self.det_w2 = np.zeros((nd, nb)), np.zeros((nd, nb))
        self.det_fluor_w, self.det_fluor_w2 = np.zeros((nd, nb)), np.zeros((nd, nb))
        self.tot_sq = np.zeros((nd, 2))
        self.by_emitter = np.zeros((nd, max(self.n_fluorophores, 1), nb))
        self.mis = np.zeros((nd, N_MIS))
        self.nee_work = np.zeros(N_NEE_WORK, dtype=np.int64)
        self.cam_mis = np.zeros((self.n_cameras, N_MIS))

    def add_chunks(self, raw: tuple, n_photons: np.ndarray) -> None:
        super().add_chunks(raw[:15], n_photons)
        for total, rows in ((self.det_w, raw[15]), (self.det_w2, raw[16]), (self.det_fluor_w, raw[17]),
                            (self.det_fluor_w2, raw[18]), (self.tot_sq, raw[19]), (self.by_emitter, raw[20]),
                            (self.mis, raw[21]), (self.cam_mis, raw[23])):
            add_rows_in_order(total, rows)
        self.nee_work += raw[22].sum(axis=0)
        off = np.ones(self.n_detectors, dtype=bool) if self.nee_on is None else ~self.nee_on
        if off.any():
            # per-photon values 0 or 1 (a photon escapes once): sums and sums of squares are the counts (integers
            # below 2^53: the same floats as adding them chunk by chunk)
            count = raw[5][:, off].sum(axis=0).astype(float)
            fluor = raw[6][:, off].sum(axis=0).astype(float)
            fl = fluor.sum(axis=1)
            self.det_w[off] += count
            self.det_w2[off] += count
            self.det_fluor_w[off] += fl
            self.det_fluor_w2[off] += fl
            self.tot_sq[off, 0] += count.sum(axis=1)
            self.tot_sq[off, 1] += fl.sum(axis=1)
            self.by_emitter[off] += fluor
            self.mis[off, kb.MIS_FORWARD_ONLY] += count.sum(axis=1)

    def estimates(self, fluorescence: bool, bins: slice | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per-bin means (nd, nb) per launched photon and their standard errors, the band totals (nd,) and theirs.

        With ``bins`` (a cropped run grid) the totals are those of the kept bins, and their variance the sum of
        the bins' (the covariance between a photon's bins is not kept per bin: exact for the fluorescence of one
        event, which a photon puts in one bin; the elastic light in the run grid's extra bins is left out)."""
        s, s2 = (self.det_fluor_w, self.det_fluor_w2) if fluorescence else (self.det_w, self.det_w2)
        n = max(self.photons, 1)
        if bins is not None:
            s, s2 = s[:, bins], s2[:, bins]
            se = mean_stderr(s, s2, n)
            return s / n, se, s.sum(axis=1) / n, np.sqrt((se * se).sum(axis=1))
        col = 1 if fluorescence else 0
        return s / n, mean_stderr(s, s2, n), s.sum(axis=1) / n, mean_stderr(s.sum(axis=1), self.tot_sq[:, col], n)


def nee_geometry(scene, ki: KernelInputs, nee: Sequence[bool] | None = None) -> np.ndarray:
    """The kernel's connection geometry ``geo`` (nd, ``N_GEO``; the ``G_*`` columns of
    :mod:`simulator.kernels.bidirectional`): NEE on or off (:func:`simulator.planner.nee_policy`), the face's
    planes and indices, the aperture and its bounding rectangle cut to the face, and the acceptance cone's reach
    coefficients (:func:`simulator.kernels.bidirectional.nee_region`). ``nee`` overrides the policy per detector
    (tests; a slab's whole face stays off)."""
    nd = ki.det_face.shape[0]
    geo = np.zeros((nd, kb.N_GEO))
    policy = [use for use, _ in nee_policy(scene, ki)] if nee is None else list(nee)
    for k, use in enumerate(policy):
        face = int(ki.det_face[k])
        a = face >> 1
        high = bool(face & 1)
        row = geo[k]
        row[kb.G_AXIS] = a
        row[kb.G_SGN] = 1.0 if high else -1.0
        row[kb.G_P_IN] = ki.inner_hi[a] if high else ki.inner_lo[a]
        row[kb.G_P_OUT] = ki.outer_hi[a] if high else ki.outer_lo[a]
        row[kb.G_H_WALL] = abs(row[kb.G_P_OUT] - row[kb.G_P_IN]) if ki.has_walls else 0.0
        row[kb.G_N_AIR] = ki.n_out[face]
        row[kb.G_COS_MIN] = ki.det_cos_min[k]
        row[kb.G_R2] = ki.det_r2[k]
        row[kb.G_CENTRE:kb.G_CENTRE + 3] = ki.det_centre[k]
        row[kb.G_INNER_LO:kb.G_INNER_LO + 3] = ki.inner_lo
        row[kb.G_INNER_HI:kb.G_INNER_HI + 3] = ki.inner_hi
        r = math.sqrt(ki.det_r2[k])
        for c in range(3):
            if c != a:
                row[kb.G_NEE_LO + c] = max(ki.outer_lo[c], ki.det_centre[k, c] - r)
                row[kb.G_NEE_HI + c] = min(ki.outer_hi[c], ki.det_centre[k, c] + r)
        row[kb.G_N_MEDIUM] = ki.n_medium
        row[kb.G_N_WALL] = ki.n_wall
        row[kb.G_WALLS] = 1.0 if ki.has_walls else 0.0
        cut = aperture_area_cm2(scene, ki, k)
        # never for a tilted collection axis (its cone is not about the face normal, which NEE's region assumes)
        tilted = bool(np.any(ki.det_axis[k] != 0.0))
        row[kb.G_ON] = 1.0 if use and cut > 0 and math.isfinite(cut) and not tilted else 0.0
        # the largest Snell invariant inside the acceptance cone, k_c = n_out sin(theta_c), reaches
        # rho(k_c) = h k_c / sqrt(n_m^2 - k_c^2) + t_wall k_c / sqrt(n_w^2 - k_c^2) sideways
        k_c = float(ki.n_out[face]) * math.sqrt(max(0.0, 1.0 - float(ki.det_cos_min[k]) ** 2))
        layers = [float(ki.n_medium)] + ([float(ki.n_wall)] if ki.has_walls else [])
        if k_c < min(layers):
            row[kb.G_REACH_M] = k_c / math.sqrt(ki.n_medium ** 2 - k_c ** 2)
            row[kb.G_REACH_W] = row[kb.G_H_WALL] * k_c / math.sqrt(ki.n_wall ** 2 - k_c ** 2) if ki.has_walls else 0.0
        else:
            row[kb.G_REACH_M] = row[kb.G_REACH_W] = math.inf
    return np.ascontiguousarray(geo)


def bidirectional_error(tally: BidirectionalTally, rule: StoppingRule | None) -> float:
    """Relative error of the stopping rule's signal (the MIS estimates' per-photon errors)."""
    if rule is None or tally.photons == 0 or tally.n_detectors == 0:
        return math.nan
    return rule.error(*tally.estimates(rule.fluorescence))


def run_bidirectional(scene, ki: KernelInputs, *, photons: int, seed: int, chunk_photons: int, threads: int = 1,
                      batch_chunks: int | None = None, progress: Progress | None = None,
                      rule: StoppingRule | None = None, runner: Runner | None = None,
                      beta: float = MIS_BETA, tau: float = ROULETTE_TAU,
                      nee: Sequence[bool] | None = None) -> BidirectionalTally:
    """Trace ``photons`` photons with NEE to the face detectors and MIS (arguments as
    :func:`simulator.estimators.forward.run_forward`; ``beta`` the power heuristic's exponent, ``tau`` the
    connection roulette's threshold, 0 for none; ``nee`` overrides the NEE policy per detector)."""
    nd, nb = ki.det_face.shape[0], ki.source_cdf.shape[0]
    cells = int(sum(int(np.prod(s)) for s in ki.cam_shape))
    groupings = ({name: Grouping(reduce, groups) for name, (reduce, groups) in image_groupings(scene, ki).items()}
                 if cells else {})
    tally = BidirectionalTally(n_detectors=nd, n_bins=nb, n_fluorophores=ki.quantum_yield.shape[0],
                               camera_cells=cells, groupings=groupings, n_cameras=int(ki.cam_pos.shape[0]))
    geo = nee_geometry(scene, ki, nee)
    tally.nee_on = geo[:, kb.G_ON] != 0.0
    n_groups = sum(g.groups for g in groupings.values())
    # light tracing's per-chunk image and its moments besides the detectors' arrays
    bytes_per_chunk = (8 * max(1, nd) * nb * (6 + 2 * max(1, ki.quantum_yield.shape[0])) + 1024 + 64 * cells
                       + 32 * n_groups)
    max_batch = max(threads, min(64 * threads, MAX_BATCH_BYTES // bytes_per_chunk))
    # without cameras the variant compiled without their code (a shorter first compilation; the same tallies)
    kernel = run_chunks if cells else run_chunks_faces
    tally.stopping = run_kernel(
        runner, kernel, (ki, PER_CHUNK, PER_CHUNK, geo, float(beta), float(tau)), seed=seed,
        per_chunk=lambda n: (np.ascontiguousarray(n),),
        add=lambda raw, part, arrays: tally.add_chunks(raw, arrays[0][part]), photons=photons,
        chunk_photons=chunk_photons, threads=threads, max_batch=max_batch,
        error=lambda: bidirectional_error(tally, rule), rule=rule, batch_chunks=batch_chunks, progress=progress)
    return tally


def forward_only(scene, ki: KernelInputs) -> bool:
    """Whether the scene is one strategy only: no face detector gets NEE (:func:`simulator.planner.nee_policy`) and
    there is no camera. Every path then has forward weight 1 and bidirectional *is* the forward estimator: it runs
    the forward kernel and its result path (the plan says so), without the walk's MIS bookkeeping."""
    return ki.cam_pos.shape[0] == 0 and not any(use for use, _ in nee_policy(scene, ki))


def run(scene, ki: KernelInputs, **kw) -> BidirectionalTally | forward.Tally:
    """The registry's entry (:data:`simulator.estimators.ESTIMATORS`): :func:`run_bidirectional`, or the forward
    estimator's run where the scene is :func:`forward_only`."""
    if forward_only(scene, ki):
        return forward.run(scene, ki, **kw)
    return run_bidirectional(scene, ki, **kw)


def detector_spectra(tally: BidirectionalTally, names: list[str], centres_nm: np.ndarray, step_nm: float,
                     fluorophores: Sequence[str] = (), bins: slice | None = None) -> dict[str, DetectorSpectrum]:
    """Per-detector MIS spectra in photons per nm per launched photon."""
    mean, se, total, total_se = tally.estimates(False, bins)
    fmean, fse, ftotal, ftotal_se = tally.estimates(True, bins)
    n = max(tally.photons, 1)
    by_em = tally.by_emitter if bins is None else tally.by_emitter[..., bins]
    return {name: DetectorSpectrum(
        wavelength_nm=[float(x) for x in centres_nm], photons_per_nm=(mean[k] / step_nm).tolist(),
        photons_per_nm_stderr=(se[k] / step_nm).tolist(), fluorescence_photons_per_nm=(fmean[k] / step_nm).tolist(),
        fluorescence_photons_per_nm_stderr=(fse[k] / step_nm).tolist(), total=float(total[k]),
        total_stderr=float(total_se[k]), fluorescence_total=float(ftotal[k]),
        fluorescence_total_stderr=float(ftotal_se[k]),
        fluorescence_by_fluorophore={fl: (by_em[k, i] / n / step_nm).tolist() for i, fl in enumerate(fluorophores)}
        if len(fluorophores) > 1 else {})
        for k, name in enumerate(names)}


def strategy_shares(tally: BidirectionalTally) -> np.ndarray:
    """Share of each detector's estimate made by NEE, by weighted forward escapes NEE could also make, and by
    forward escapes it could not (nd, 3; rows of a detector with no signal are 0)."""
    s = tally.mis.sum(axis=1, keepdims=True)
    return np.divide(tally.mis, s, out=np.zeros_like(tally.mis), where=s > 0)


def result_fields(scene, ki: KernelInputs, tally: BidirectionalTally | forward.Tally) -> dict:
    """The forward estimator's fields, with the face detectors' MIS spectra and the NEE work, and the cameras'
    MIS images (light tracing's fields, ``estimator`` "bidirectional"); a forward tally's (:func:`forward_only`)
    are the forward estimator's."""
    fields = forward.result_fields(scene, ki, tally)
    if not isinstance(tally, BidirectionalTally):
        return fields
    fields["detectors"] = detectors(scene, ki, tally)
    n = max(tally.photons, 1)
    fields["work"]["nee_connections_per_photon"] = float(tally.nee_work[NW_CONNECTIONS] / n)
    fields["work"]["nee_nonzero_connections_per_photon"] = float(tally.nee_work[NW_NONZERO] / n)
    if tally.camera_cells:
        fields["cameras"] = camera_results_from_image(
            scene, ki, photons=tally.photons, image=tally.image,
            image_stderr=tally.stderr(tally.image, tally.image_sq, tally.image_n),
            groups={name: tally.group(name) for name in tally.groupings}, estimator="bidirectional")
        # the share of the cameras' images (all cameras) made by each strategy: NEE, lens hits NEE also makes
        # (MIS-weighted), lens hits it cannot make (weight 1)
        m = tally.cam_mis.sum(axis=0)
        total = float(m.sum())
        for key, col in (("camera_nee_share", kb.MIS_NEE), ("camera_forward_weighted_share", kb.MIS_FORWARD),
                         ("camera_forward_only_share", kb.MIS_FORWARD_ONLY)):
            fields["work"][key] = float(m[col] / total) if total > 0 else 0.0
    return fields


def detectors(scene, ki: KernelInputs, tally: BidirectionalTally | forward.Tally,
              bins: slice | None = None) -> dict[str, DetectorSpectrum]:
    """The face detectors' MIS spectra on ``scene``'s grid (``bins``: see
    :func:`simulator.estimators.forward.detectors`; a forward tally's: forward's)."""
    if not isinstance(tally, BidirectionalTally):
        return forward.detectors(scene, ki, tally, bins)
    grid = scene.spectral_grid
    return detector_spectra(tally, [d.name for d in scene.face_detectors], grid.centres_nm, grid.step_nm,
                            [f.name for f in scene.medium.fluorophores], bins)
