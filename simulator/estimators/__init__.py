"""Estimators: one per file, and the table that maps a scene's estimator and the planner's kernel to them.

``forward`` traces photons from the light to the detectors, on the analog kernel (:mod:`.forward`: every
quantity, fluorescence included) or, where nothing fluoresces, on the weighted kernel (:mod:`.weighted`:
absorption carried as weight); ``path_fluorescence`` (:mod:`.path_fluorescence`, Abdellah et al. 2017) estimates
the detected single-event fluorescence from detector-side paths and a light-side complement; ``light_tracing``
(:mod:`.light_tracing`) is the forward walk with next-event estimation to the cameras; ``bidirectional``
(:mod:`.bidirectional`) combines next-event estimation to the face detectors and the cameras with the walk's
escapes and lens hits by multiple importance sampling. :mod:`.driver` is
the chunk loop they share.

Adding an estimator is one module with a ``run(scene, ki, **run_options) -> tally`` and a
``result_fields(scene, ki, tally) -> dict`` (the :class:`~simulator.result.SimulationResult` fields, with
``photons``, ``chunks`` and the estimator's ``warnings``), a ``detectors(scene, ki, tally, bins)`` (its detector
spectra on a scene's own bins of a widened run grid), and one entry in :data:`ESTIMATORS`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from . import bidirectional, camera_paths, forward, light_tracing, path_camera, raman_forced, weighted


@dataclass(frozen=True)
class Estimator:
    """How a scene runs: its tally (``run``) and the result fields the tally gives (``result_fields``)."""

    run: Callable[..., Any]
    result_fields: Callable[[Any, Any, Any], dict]
    detectors: Callable[..., dict]
    """``detectors(scene, ki, tally, bins)``: the detector spectra on ``scene``'s grid from the run-grid ``bins``
    (a run grid widened for an off-grid source: :func:`simulator.instrument.run_scene`)."""


ESTIMATORS: dict[tuple[str, str], Estimator] = {
    ("forward", "analog"): Estimator(forward.run, forward.result_fields, forward.detectors),
    ("forward", "weighted"): Estimator(weighted.run, weighted.result_fields, weighted.detectors),
    ("path_fluorescence", "analog"): Estimator(path_camera.run, path_camera.result_fields_any,
                                                     path_camera.detectors),
    ("light_tracing", "analog"): Estimator(light_tracing.run, light_tracing.result_fields, light_tracing.detectors),
    ("forward", "raman_forced"): Estimator(raman_forced.run, raman_forced.result_fields, raman_forced.detectors),
    ("bidirectional", "analog"): Estimator(bidirectional.run, bidirectional.result_fields, bidirectional.detectors),
}
"""``(scene.estimator, plan.kernel)`` -> :class:`Estimator`."""



def estimator_for(scene, kernel: str) -> Estimator:
    """The estimator of a planned scene: ``ESTIMATORS[(scene.estimator, kernel)]``, with the camera paths of the
    scene's ``scenery`` added to its cameras (:func:`.camera_paths.lit`) when it has one."""
    base = ESTIMATORS[(scene.estimator, kernel)]
    return camera_paths.lit(base) if getattr(scene, "scenery", None) is not None else base


__all__ = ["ESTIMATORS", "Estimator", "estimator_for"]
