"""The model planner: which physics a scene needs, decided before it runs, and reported as ``result.plan``.

For every effect the plan says whether it is modelled, why, and, where it is left out, an estimate of the size of
what was left out relative to the detected signal, against the run's target error. Shortcuts change only how a
scene is computed, never what it means; each is tested against the full model (tests/simulator/test_planner.py).

Decisions
---------
* **Fluorescence** is modelled when a fluorophore with a non-zero quantum yield absorbs at a source wavelength
  (and ``max_fluorescence_events`` is not 0). Otherwise the run is elastic, and where the medium does not scatter
  (unless the scene has a camera, whose images count photons, or ``shortcuts`` is false, or ``elastic_kernel``
  says otherwise) it runs on the weighted elastic kernel (:mod:`simulator.kernels.weighted`): absorption is
  carried as the packet's weight instead of ending it. In scattering media that kernel measured 0.05x-1.0x the
  analog one's speed to a given error (bench/shortcuts.py), so there it runs only when ``elastic_kernel`` is
  ``"weighted"``.
* **Scattering** is modelled where mu_s > 0 at a used wavelength. Without it, on the weighted elastic kernel,
  every flight is an exact Beer-Lambert flight to the next surface: the weight transmitted is ``exp(-mu_a L)``,
  with no sampling of where light is absorbed. (With fluorescence the analog kernel samples the absorption
  point, which is what decides where emission starts.)
* **Fresnel work** is done only at interfaces whose indices differ (an index-matched interface transmits
  without a reflectance draw).
* **Walls** (glass) are traced only where the scene has them.
* **Reabsorption cascades** (a fluorescence photon absorbed by a fluorophore and re-emitted) are modelled unless
  the scene leaves ``max_fluorescence_events`` unset, gives a target error, and the estimated share of the
  detected fluorescence that cascades carry, ``2 x QY_max x P_reabs``, is below a quarter of the target error;
  then the run stops at one fluorescence event (a reabsorbed photon is absorbed). ``P_reabs`` is the emitted
  photon's probability of being absorbed by a fluorophore on its way out: the emission spectrum averaged over
  ``mu_a,fl / mu_a (1 - exp(-mu_a L))`` over an escape path ``L`` (see :func:`reabsorption_probability`). It
  is an order-of-magnitude estimate, chosen to err high, hence also the factors 2 and 1/4.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, Field

from .lower import KernelInputs, emission_distributions, lower_scene, source_indices
from .scene import Scene
from .solvents import SOLVENT_SCATTERING
from .stopping import QUALITY_TARGETS

CASCADE_SAFETY = 2.0
CASCADE_FRACTION_OF_TARGET = 0.25
RAMAN_FRACTION_OF_TARGET = 0.25
"""``medium.raman``: warned about (false) or modelled ("auto") when its estimated share exceeds this x the target."""


class PlanItem(BaseModel):
    """One effect: modelled or not, why, and the estimated relative size of what was left out."""

    effect: str
    modelled: bool
    reason: str
    left_out_estimate: float | None = None
    """Estimated share of the detected signal carried by what was left out (None when modelled)."""


class Plan(BaseModel):
    """What the run models (``result.plan``)."""

    target_relative_error: float | None
    items: list[PlanItem]
    shortcuts: list[str]
    """Scene changes the planner made (e.g. ``max_fluorescence_events: 1``) and the kernel it chose."""
    warnings: list[str] = Field([], exclude_if=lambda v: not v)
    """What the run leaves out that may matter at its target (added to ``result.warnings``; left out of the JSON
    when empty)."""
    kernel: Literal["analog", "weighted", "raman_forced"] = "analog"
    """The forward kernel that runs the scene: ``"analog"`` (simulator/kernels/transport.py), ``"raman_forced"``
    (simulator/kernels/raman.py: a non-fluorescing scene with the solvent's Raman scattering) or ``"weighted"``
    (simulator/kernels/weighted.py, the scene's ``elastic_kernel: "weighted"``); for estimator
    ``path_fluorescence``, ``"analog"``. With ``scene.estimator`` it picks the estimator
    (:data:`simulator.estimators.ESTIMATORS`)."""


def _target(scene) -> float | None:
    if scene.target_relative_error is not None:
        return scene.target_relative_error
    if scene.quality is not None:
        return QUALITY_TARGETS[scene.quality]
    return None


def _sizes_cm(ki: KernelInputs) -> tuple[float, float]:
    """Half the smallest and the sum of the finite inner dimensions (inf, inf for none)."""
    size = np.asarray(ki.inner_hi) - np.asarray(ki.inner_lo)
    finite = size[np.isfinite(size)]
    if not finite.size:
        return math.inf, math.inf
    return 0.5 * float(finite.min()), float(finite.sum())


def reabsorption_probability(ki: KernelInputs) -> float:
    """P_reabs: the QY-weighted emission's probability of absorption by a fluorophore before it escapes.

    Per emission bin, ``mu_a,fl / mu_a (1 - exp(-mu_a L))`` with ``mu_a`` all absorption and the escape path
    ``L = S max(1, mu_s' h)``: ``S`` the sum of the inner dimensions (light guided by total internal reflection
    crosses the medium several times), ``h`` half the smallest, ``mu_s' h`` the diffusive lengthening. In a slab
    (infinite laterally) guided light never escapes: ``L`` is infinite there. An upper-side estimate on purpose.
    """
    nf = ki.quantum_yield.shape[0]
    if nf == 0:
        return 0.0
    nb = ki.source_cdf.shape[0]
    mu_t = ki.mu_t[:nb]
    cdf = ki.interact_cdf[:nb]
    mu_fl = mu_t * (cdf[:, 1 + nf] - cdf[:, 1])
    mu_a = ki.mu_a[:nb]
    mu_s_reduced = ki.mu_s[:nb] * (1.0 - ki.g[:nb])
    h, total = _sizes_cm(ki)
    length = total * np.maximum(1.0, mu_s_reduced * h) if math.isfinite(total) else np.full(nb, math.inf)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        p = np.where(mu_a > 0, mu_fl / np.where(mu_a > 0, mu_a, 1.0) * -np.expm1(-mu_a * length), 0.0)
    f = emission_distributions(ki)
    w = f * ki.quantum_yield[:, None]
    weight = w.sum()
    return float((w.sum(axis=0) * p).sum() / weight) if weight > 0 else 0.0


def raman_share(scene: Scene, ki: KernelInputs) -> float:
    """Estimated share of the solvent's Raman light in the light the medium sends out of the beam's way.

    The Raman light the source's beam makes along its path ``L`` through the medium,
    ``b_r (1 - exp(-mu_t L)) / mu_t``, against that plus the other light it redirects there: scattering and
    fluorescence, ``(mu_s + sum_i QY_i mu_a,i) (1 - exp(-mu_t L)) / mu_t``. The beam's transmitted light is left out
    of the denominator, so for detectors that see it the estimate errs high, as intended. 0 without a solvent of
    :data:`simulator.solvents.SOLVENT_SCATTERING`.
    """
    props = SOLVENT_SCATTERING.get(scene.medium.solvent or "")
    if props is None:
        return 0.0
    src = source_indices(ki)
    lam = 1.0 / ki.inv_wavelength[src]
    b_r = props.raman_per_cm(lam)
    nf = ki.quantum_yield.shape[0]
    cdf = ki.interact_cdf[src]
    mu_t = ki.mu_t[src]
    other = ki.mu_s[src].copy()
    for i in range(nf):
        other = other + ki.quantum_yield[i] * mu_t * (cdf[:, 2 + i] - cdf[:, 1 + i])
    # the path factor (1 - exp(-mu_t L)) / mu_t is common to both and cancels
    return float((b_r / (b_r + other)).max())


NEE_ETENDUE_FRACTION = 0.02
"""Estimator ``bidirectional``: a face detector gets next-event estimation when its étendue is at most this
fraction of its whole face's (aperture area cut to the face over the face's area, times sin^2 of the acceptance
half-angle); larger detectors are reached often enough by forward photons that the connections cost more than
they save. Measured (bench/estimators.py, docs/performance.md): in the dilute EGFP cuvette in 1% Intralipid a
0.3 cm aperture with a 20 degree cone (fraction 0.0062) reached 1% 3.7x sooner than forward, the same aperture
with every direction accepted (0.053) 0.8x as fast; in the lightly scattering cuvette of
tests/simulator/test_bidirectional.py the 0.3 cm / 20 degree aperture (0.015) gained more than 3x per photon."""


def aperture_area_cm2(scene: Scene, ki: KernelInputs, k: int) -> float:
    """Area (cm^2) of face detector ``k``'s aperture cut to its face's outer rectangle (inf for a slab's whole
    face): the disk's chords clipped to the rectangle, integrated in closed form between their kinks (the
    antiderivative of sqrt(r^2 - u^2) is (u sqrt(r^2 - u^2) + r^2 asin(u / r)) / 2)."""
    face = int(ki.det_face[k])
    a = face >> 1
    c1, c2 = (a + 1) % 3, (a + 2) % 3
    x0, x1 = float(ki.outer_lo[c1]), float(ki.outer_hi[c1])
    y0, y1 = float(ki.outer_lo[c2]), float(ki.outer_hi[c2])
    r2 = float(ki.det_r2[k])
    if not math.isfinite(r2):
        return (x1 - x0) * (y1 - y0)
    r = math.sqrt(r2)
    cx, cy = float(ki.det_centre[k, c1]), float(ki.det_centre[k, c2])
    lo, hi = max(x0, cx - r), min(x1, cx + r)
    if not hi > lo:
        return 0.0

    def half_chord(x: float) -> float:
        return math.sqrt(max(r2 - (x - cx) ** 2, 0.0))

    def big_g(x: float) -> float:
        u = min(max(x - cx, -r), r)
        return 0.5 * (u * math.sqrt(max(r2 - u * u, 0.0)) + r2 * math.asin(u / r))

    kinks = {cx + sgn * math.sqrt(r2 - (yy - cy) ** 2) for yy in (y0, y1) if abs(yy - cy) < r for sgn in (-1.0, 1.0)}
    xs = [lo, *sorted(x for x in kinks if lo < x < hi), hi]
    area = 0.0
    for xa, xb in zip(xs[:-1], xs[1:], strict=True):
        s = half_chord(0.5 * (xa + xb))
        if min(y1, cy + s) <= max(y0, cy - s):
            continue  # the disk misses the rectangle's rows on this piece
        arc = big_g(xb) - big_g(xa)
        top = y1 * (xb - xa) if y1 <= cy + s else cy * (xb - xa) + arc
        bottom = y0 * (xb - xa) if y0 >= cy - s else cy * (xb - xa) - arc
        area += top - bottom
    return area


def nee_policy(scene: Scene, ki: KernelInputs) -> list[tuple[bool, str]]:
    """Estimator ``bidirectional``: per face detector, whether it gets next-event estimation, and why
    (:data:`NEE_ETENDUE_FRACTION`)."""
    out = []
    for k, det in enumerate(scene.face_detectors):
        if det.axis is not None:
            # NEE's connections accept the cone about the face normal; the walk's escapes test the tilted cone
            out.append((False, "tilted collection axis (axis): forward escapes only"))
            continue
        area = aperture_area_cm2(scene, ki, k)
        if not math.isfinite(area):
            out.append((False, "the whole face of a slab has no finite area to sample: forward escapes only"))
            continue
        face = int(ki.det_face[k])
        a = face >> 1
        c1, c2 = (a + 1) % 3, (a + 2) % 3
        face_area = float((ki.outer_hi[c1] - ki.outer_lo[c1]) * (ki.outer_hi[c2] - ki.outer_lo[c2]))
        half = det.acceptance_half_angle_deg
        sin2 = 1.0 if half >= 90.0 else math.sin(math.radians(half)) ** 2
        fraction = sin2 * (area / face_area if math.isfinite(face_area) else 0.0)
        if fraction <= NEE_ETENDUE_FRACTION:
            out.append((True, f"étendue {fraction:.3g} of the whole face's (at most {NEE_ETENDUE_FRACTION:g}): "
                              "NEE and forward escapes, power heuristic"))
        else:
            out.append((False, f"étendue {fraction:.3g} of the whole face's (above {NEE_ETENDUE_FRACTION:g}): "
                               "forward escapes only"))
    return out


def plan_scene(scene: Scene, ki: KernelInputs) -> tuple[Plan, dict]:
    """The plan of a validated scene and its lowered inputs, and the scene changes its shortcuts make."""
    target = _target(scene)
    items: list[PlanItem] = []
    changes: dict = {}
    shortcuts: list[str] = []
    nf = ki.quantum_yield.shape[0]
    src = source_indices(ki)
    cdf = ki.interact_cdf
    absorbs = np.zeros(nf, dtype=bool)
    for i in range(nf):
        absorbs[i] = bool(np.any(cdf[src, 2 + i] - cdf[src, 1 + i] > 0)) and ki.quantum_yield[i] > 0
    fluorescence = bool(absorbs.any()) and ki.max_fluorescence_events != 0
    if fluorescence:
        items.append(PlanItem(effect="fluorescence", modelled=True,
                              reason=f"{int(absorbs.sum())} fluorophore(s) absorb at the source wavelengths"))
    else:
        why = ("max_fluorescence_events is 0" if ki.max_fluorescence_events == 0 and nf
               else "no fluorophore with a quantum yield absorbs at the source wavelengths" if nf
               else "no fluorophores")
        items.append(PlanItem(effect="fluorescence", modelled=False, reason=f"elastic run: {why}",
                              left_out_estimate=0.0))
    kernel: Literal["analog", "weighted", "raman_forced"] = "analog"
    scattering = bool(np.any(ki.mu_s > 0))
    if not fluorescence and scene.estimator == "forward":
        raman = bool(ki.solvent_on and np.any(ki.raman_mu > 0))
        if (raman and scene.shortcuts and not ki.cam_pos.shape[0] and scene.elastic_kernel != "analog"
                and not scene.time_tallies):  # the forced kernel carries no photon time
            why_not = None
            kernel = "raman_forced"
            shortcuts.append("forced Raman kernel (every flight's Raman light carried as a weighted secondary; "
                             "nothing fluoresces)")
        elif ki.solvent_on:
            why_not = ("the solvent's Raman or molecular scattering is modelled (the weighted elastic kernel has "
                       "neither)")
        elif not scene.shortcuts:
            why_not = "shortcuts is false"
        elif ki.cam_pos.shape[0]:
            why_not = "the scene has a camera (its images count analog photons)"
        elif scene.device == "gpu":
            why_not = "device is 'gpu' (the GPU runs the analog kernel only)"
        elif scene.time_tallies:
            why_not = "the scene has time tallies (time_gate_ns or max_time_ns: photon time is on the analog kernel)"
        elif scene.elastic_kernel == "analog":
            why_not = "elastic_kernel is 'analog' (the scene's choice)"
        elif scene.elastic_kernel == "auto" and scattering:
            why_not = ("the medium scatters: there the weighted kernel measured 0.05x to 1.0x the analog kernel's "
                       "speed to a given error (bench/shortcuts.py); elastic_kernel 'weighted' forces it")
        else:
            why_not = None
            kernel = "weighted"
            why = "elastic_kernel is 'weighted'" if scene.elastic_kernel == "weighted" else "nothing fluoresces"
            shortcuts.append(f"weighted elastic kernel (absorption as weight, roulette; {why})")
        if why_not:
            items.append(PlanItem(effect="weighted elastic kernel", modelled=False,
                                  reason=f"analog kernel: {why_not}", left_out_estimate=0.0))
    if scattering:
        reason = "mu_s > 0 at used wavelengths"
    elif kernel == "weighted":
        reason = "mu_s = 0: every flight is an exact Beer-Lambert flight to the next surface (weight exp(-mu_a L))"
    else:
        reason = "mu_s = 0: straight flights to the next surface; the analog kernel samples the absorption point"
    items.append(PlanItem(effect="scattering", modelled=scattering, reason=reason,
                          left_out_estimate=None if scattering else 0.0))
    if ki.has_walls:
        items.append(PlanItem(effect="walls", modelled=True, reason=f"glass of index {ki.n_wall:g}"))
    else:
        items.append(PlanItem(effect="walls", modelled=False, reason="the scene has no walls or slides",
                              left_out_estimate=0.0))
    inner = ki.n_wall if ki.has_walls else ki.n_medium
    faces = [2 * a + s for a in range(3) for s in range(2)] if not ki.slab else [4, 5]
    matched_out = [f for f in faces if ki.n_out[f] == inner]
    pairs = [f"ambient/{'glass' if ki.has_walls else 'medium'} at {len(faces) - len(matched_out)} of "
             f"{len(faces)} faces"]
    if ki.has_walls:
        pairs.append("glass/medium" + (" (index-matched: no Fresnel work)" if ki.n_wall == ki.n_medium else ""))
    all_matched = len(matched_out) == len(faces) and (not ki.has_walls or ki.n_wall == ki.n_medium)
    items.append(PlanItem(effect="Fresnel reflection and refraction", modelled=not all_matched,
                          reason=("every interface is index-matched: no Fresnel work" if all_matched
                                  else "at " + "; ".join(pairs)),
                          left_out_estimate=0.0 if all_matched else None))
    if fluorescence:
        p_re = reabsorption_probability(ki)
        share = CASCADE_SAFETY * float(ki.quantum_yield.max()) * p_re
        if ki.max_fluorescence_events == 1:
            items.append(PlanItem(effect="reabsorption cascades", modelled=False,
                                  reason="max_fluorescence_events is 1 (the scene's choice)",
                                  left_out_estimate=share))
        elif scene.shortcuts and scene.max_fluorescence_events is None and target is not None and \
                share < CASCADE_FRACTION_OF_TARGET * target:
            changes["max_fluorescence_events"] = 1
            shortcuts.append("max_fluorescence_events: 1 (reabsorption cascades negligible)")
            items.append(PlanItem(effect="reabsorption cascades", modelled=False,
                                  reason=(f"estimated share {share:.2g} of the fluorescence is below "
                                          f"{CASCADE_FRACTION_OF_TARGET:g} x the target error {target:g}"),
                                  left_out_estimate=share))
        else:
            reason = (f"estimated share {share:.2g} of the fluorescence" +
                      (f" is not below {CASCADE_FRACTION_OF_TARGET:g} x the target error {target:g}"
                       if target is not None else " (no target error: everything is modelled)"))
            if scene.max_fluorescence_events is not None:
                reason = f"max_fluorescence_events is {scene.max_fluorescence_events} (the scene's choice); " + reason
            elif not scene.shortcuts:
                reason = "shortcuts is false; " + reason
            items.append(PlanItem(effect="reabsorption cascades", modelled=True, reason=reason))
    raman_on = bool(ki.solvent_on and np.any(ki.raman_mu > 0))
    if (fluorescence and raman_on and scene.estimator == "forward" and scene.shortcuts and not ki.cam_pos.shape[0]
            and not scene.time_tallies):
        kernel = "raman_forced"
        shortcuts.append("forced Raman kernel (Raman light and fluorescence carried as weighted secondaries of every "
                         "flight; reabsorption as discrete events)")
    warnings: list[str] = []
    if scene.medium.raman is not True and scene.medium.solvent in SOLVENT_SCATTERING:
        share = raman_share(scene, ki)
        big = target is None or share > RAMAN_FRACTION_OF_TARGET * target
        if scene.medium.raman == "auto" and big:
            # plan the scene with Raman modelled (its kernel choice depends on it), and say why
            medium = {**scene.medium.model_dump(exclude_unset=True), "raman": True}
            with_raman = Scene.model_validate({**scene.model_dump(exclude_unset=True), "medium": medium})
            plan, changes = plan_scene(with_raman, lower_scene(with_raman))
            changes["medium"] = {**medium, **changes.get("medium", {})}
            plan.items.insert(0, PlanItem(effect="solvent Raman scattering", modelled=True, reason=(
                f"medium.raman 'auto': estimated share {share:.2g}" + (
                    f" exceeds {RAMAN_FRACTION_OF_TARGET:g} x the target error {target:g}" if target is not None
                    else " (no target error: everything is modelled)"))))
            return plan, changes
        if scene.medium.raman == "auto":
            items.append(PlanItem(effect="solvent Raman scattering", modelled=False, reason=(
                f"medium.raman 'auto': estimated share {share:.2g} is below {RAMAN_FRACTION_OF_TARGET:g} x the "
                f"target error {target:g}"), left_out_estimate=share))
        elif target is not None and big:
            # only where it matters: scenes below the threshold keep their plan (and result JSON) unchanged
            items.append(PlanItem(effect="solvent Raman scattering", modelled=False,
                                  reason="medium.raman is false (the default)", left_out_estimate=share))
            warnings.append(f"the solvent's Raman scattering is not modelled (medium.raman false) but its estimated "
                            f"share {share:.2g} of the light exceeds {RAMAN_FRACTION_OF_TARGET:g} x the target error "
                            f"{target:g}: set medium.raman to true or \"auto\"")
    if scene.estimator == "bidirectional":
        policy = nee_policy(scene, ki)
        for det, (on, why) in zip(scene.face_detectors, policy, strict=True):
            items.append(PlanItem(effect=f"next-event estimation to detector '{det.name}'", modelled=on, reason=why,
                                  left_out_estimate=None if on else 0.0))
        if not scene.cameras and not any(on for on, _ in policy):
            # one strategy, weight 1 on every path: bidirectional is forward (estimators/bidirectional.forward_only)
            shortcuts.append("bidirectional without next-event estimation (no detector gets it, no camera): every "
                             "path has forward weight 1, so the forward kernel and its result path run")
    if scene.estimator == "path_fluorescence":
        policy = nee_policy(scene, ki)
        if any(on for on, _ in policy):
            # only where some detector gets it: scenes without keep their plan (the light side as before)
            for det, (on, why) in zip(scene.face_detectors, policy, strict=True):
                items.append(PlanItem(effect=f"light side's next-event estimation to detector '{det.name}'",
                                      modelled=on, reason=why, left_out_estimate=None if on else 0.0))
    return Plan(target_relative_error=target, items=items, shortcuts=shortcuts, kernel=kernel,
                warnings=warnings), changes
