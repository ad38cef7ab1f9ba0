"""Light tracing to the cameras (``estimator: "light_tracing"``): the forward walk with next-event estimation to
every lens from every scattering and emission (:mod:`simulator.kernels.light_tracing`), so that each photon adds
to many pixels instead of rarely one.

Everything but the cameras is the forward estimator's (the same walk and physics: ledgers, face detectors and
fluorophore tallies are analog counts, with :mod:`.forward`'s errors). A camera image is a float sum of expected
photons per cell (pixel x band x fluoresced); its standard errors come from the spread of the per-chunk images
(chunks are independent and identically distributed given their photon counts): for a cell with chunk sums I_c
of n_c photons, mean m = sum I_c / N and

    var(m) = C / (C - 1) * sum_c (I_c - n_c m)^2 / N^2,

C the number of chunks. The luminance of a pixel (and so ``median_relative_error_lit``) gets its error the same
way from its per-chunk luminance, which keeps the correlation between the bands a photon reaches.
Per-chunk images are added in chunk order (:func:`simulator.stats.add_rows_in_order`), so the result does not
depend on the batch size or the thread count.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..camera import camera_results_from_image, image_groupings
from ..kernels.light_tracing import run_chunks
from ..lower import KernelInputs
from ..runners import Runner
from ..stats import add_rows_in_order
from ..stopping import StoppingRule
from . import forward
from .driver import Progress, run_photon_chunks


@dataclass
class Grouping:
    """A linear reduction of each chunk's image to a few groups (``reduce(rows) -> (chunks, groups)``), and the
    moments of the per-chunk values: their total, sum of squares and sum of products with the chunk's photons."""

    reduce: Callable[[np.ndarray], np.ndarray]
    groups: int
    total: np.ndarray = field(init=False)
    sq: np.ndarray = field(init=False)
    xn: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.total = np.zeros(self.groups)
        self.sq = np.zeros(self.groups)
        self.xn = np.zeros(self.groups)

    def add(self, rows: np.ndarray, n: np.ndarray) -> None:
        part = self.reduce(rows)
        add_rows_in_order(self.total, part)
        add_rows_in_order(self.sq, part * part)
        add_rows_in_order(self.xn, part * n)


def add_image_chunks(tally, rows: np.ndarray, n_photons: np.ndarray) -> None:
    """Add per-chunk camera images ``rows`` (chunks, cells) of ``n_photons`` photons each to a tally's moments
    (``image``, ``image_sq``, ``image_n``, ``n_sq`` and its ``groupings``), rows in chunk order."""
    n = np.asarray(n_photons, dtype=float)[:, None]
    add_rows_in_order(tally.image, rows)
    add_rows_in_order(tally.image_sq, rows * rows)
    add_rows_in_order(tally.image_n, rows * n)
    for g in tally.groupings.values():
        g.add(rows, n)
    tally.n_sq = float(np.add.accumulate(np.concatenate(([tally.n_sq], n[:, 0] ** 2)))[-1])


def chunk_spread_stderr(total: np.ndarray, sq: np.ndarray, xn: np.ndarray, n_sq: float, big_n: float,
                        chunks: int) -> np.ndarray:
    """Standard error of ``total / N`` from the moments of ``chunks`` per-chunk sums (module docstring): their
    total, sum of squares ``sq``, sum of products with the chunk's photons ``xn``, and ``n_sq`` = sum of the
    chunks' photons squared; NaN below two chunks."""
    if chunks < 2 or big_n == 0:
        return np.full_like(total, np.nan)
    m = total / big_n
    ss = sq - 2.0 * m * xn + m * m * n_sq
    return np.sqrt(np.maximum(ss, 0.0) * chunks / (chunks - 1)) / big_n


@dataclass
class LightTally(forward.Tally):
    """A forward tally plus the light-traced camera images and the moments of their per-chunk values."""

    groupings: dict[str, Grouping] = field(default_factory=dict)
    """Per-chunk sums of the image by pixel luminance (``"luminance"``), by camera band (``"bands"``) and by
    camera energy (``"energy"``): :func:`simulator.camera.image_groupings`."""
    image: np.ndarray = field(init=False)
    image_sq: np.ndarray = field(init=False)
    image_n: np.ndarray = field(init=False)
    n_sq: float = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        self.image = np.zeros(2 * self.camera_cells)
        self.image_sq = np.zeros(2 * self.camera_cells)
        self.image_n = np.zeros(2 * self.camera_cells)

    def add_chunks(self, raw: tuple, n_photons: np.ndarray) -> None:
        super().add_chunks(raw[:14], n_photons)
        add_image_chunks(self, raw[14], n_photons)

    def stderr(self, total: np.ndarray, sq: np.ndarray, xn: np.ndarray) -> np.ndarray:
        """Standard error of ``total / N`` from the per-chunk moments (module docstring)."""
        return chunk_spread_stderr(total, sq, xn, self.n_sq, float(self.photons), self.chunks)

    def group(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Per-photon means of a grouping and their standard errors."""
        g = self.groupings[name]
        return g.total / max(self.photons, 1), self.stderr(g.total, g.sq, g.xn)


def run_light_tracing(scene, ki: KernelInputs, *, photons: int, seed: int, chunk_photons: int, threads: int = 1,
                      batch_chunks: int | None = None, progress: Progress | None = None,
                      rule: StoppingRule | None = None, runner: Runner | None = None) -> LightTally:
    """Trace ``photons`` photons with next-event estimation to the cameras (arguments as
    :func:`simulator.estimators.forward.run_forward`)."""
    cells = int(sum(int(np.prod(s)) for s in ki.cam_shape))
    groupings = {name: Grouping(reduce, groups) for name, (reduce, groups) in image_groupings(scene, ki).items()}
    tally = LightTally(n_detectors=ki.det_face.shape[0], n_bins=ki.source_cdf.shape[0],
                       n_fluorophores=ki.quantum_yield.shape[0], camera_cells=cells, groupings=groupings)
    n_groups = sum(g.groups for g in groupings.values())
    # the per-chunk image and its moments (several float copies of it while a batch is added)
    bytes_per_chunk = (16 * max(1, ki.det_face.shape[0]) * ki.source_cdf.shape[0] + 1024 + 64 * cells
                       + 32 * n_groups)
    run_photon_chunks(run_chunks, ki, tally, photons=photons, seed=seed, chunk_photons=chunk_photons,
                      threads=threads, bytes_per_chunk=bytes_per_chunk,
                      error=lambda: forward.forward_error(tally, rule), rule=rule, batch_chunks=batch_chunks,
                      progress=progress, runner=runner)
    return tally


def run(scene, ki: KernelInputs, **kw) -> LightTally:
    """The registry's entry (:data:`simulator.estimators.ESTIMATORS`)."""
    return run_light_tracing(scene, ki, **kw)


def result_fields(scene, ki: KernelInputs, tally: LightTally) -> dict:
    """The forward estimator's fields, with the cameras' images from light tracing."""
    fields = forward.result_fields(scene, ki, tally)
    fields["cameras"] = camera_results_from_image(
        scene, ki, photons=tally.photons, image=tally.image,
        image_stderr=tally.stderr(tally.image, tally.image_sq, tally.image_n),
        groups={name: tally.group(name) for name in tally.groupings})
    return fields


detectors = forward.detectors
