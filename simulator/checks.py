"""Validation checks attached to every simulation result (``result.checks``).

Energy conservation
    Both ledgers close to 1 within rounding; no detector receives more energy than the light emitted; the Stokes
    loss is non-negative; no fluorophore re-emits more photons than its quantum yield allows. Statistical checks
    pass within 4 standard errors.
Spectral agreement
    Per detector and per dye, the normalised detected fluorescence SPD against the dye's measured emission
    spectrum (its distribution over the grid's bins): spectral angle (degrees), normalised RMSE, peak and centroid
    shift (nm), each with a Monte Carlo uncertainty from a parametric (Poisson) bootstrap of the detected counts,
    and the centroid shift expected from reabsorption (inner filter): the emission times ``exp(-k(lambda) L)``,
    with ``L`` the distance from the mean excitation depth on the beam axis (Beer-Lambert at the excitation
    wavelength; in a diffusive medium one transport mean free path plus the mean depth of exp(-k z)) to the
    detector's face, and ``k`` = mu_a (Beer-Lambert) or, where the medium is diffusive over that distance
    (mu_s' L > 1), the diffusion approximation's mu_eff = sqrt(3 mu_a (mu_a + mu_s')) (see :func:`_attenuation`):
    a first-order estimate, so its tolerance is half of it.

Each check states its threshold and whether it passed. The checks read only the scene and the result, so stored
results can be checked again (the calibration and the service reuse them).
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel

from .lower import emission_distributions, source_distribution, source_indices

N_SIGMA = 4.0
LEDGER_TOLERANCE = 1e-9
BOOTSTRAP_REPLICATES = 200
MIN_COUNTS = 30
"""Below this many detected fluorescence photons, spectral agreement is reported as not assessable."""


class Check(BaseModel):
    """One pass/fail check with its value, uncertainty and threshold."""

    name: str
    passed: bool
    value: float
    stderr: float
    threshold: str


class SpectralAgreement(BaseModel):
    """Detected fluorescence of one dye at one detector against the dye's measured emission spectrum."""

    detector: str
    fluorophore: str
    counts: int
    spectral_angle_deg: float
    spectral_angle_deg_stderr: float
    spectral_angle_noise_floor_deg: float
    """Angle expected from Monte Carlo noise alone at these counts (mean of the bootstrap of the expected shape)."""
    nrmse: float
    nrmse_stderr: float
    peak_shift_nm: float
    peak_shift_nm_stderr: float
    centroid_shift_nm: float
    centroid_shift_nm_stderr: float
    expected_centroid_shift_nm: float
    """Red shift expected from reabsorption on the way to the detector (inner filter estimate)."""
    expected_spectral_angle_deg: float
    passed: bool
    threshold: str


class Checks(BaseModel):
    """All checks of a result; ``passed`` is True when every assessable check passed."""

    passed: bool
    energy: list[Check]
    spectral: list[SpectralAgreement]
    notes: list[str] = []


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na == 0 or nb == 0:
        return 90.0
    return math.degrees(math.acos(min(1.0, max(-1.0, float(a @ b) / (na * nb)))))


def _metrics(d: np.ndarray, e: np.ndarray, wl: np.ndarray) -> tuple[float, float, float, float]:
    """Spectral angle (deg), NRMSE, peak shift and centroid shift (nm) of shape ``d`` against ``e``."""
    sd, se = d.sum(), e.sum()
    dn = d / sd if sd > 0 else d
    en = e / se
    angle = _angle(dn, en)
    mask = (dn > 0) | (en > 0)
    nrmse = float(np.sqrt(np.mean((dn[mask] - en[mask]) ** 2)) / en.max())
    peak = float(wl[int(np.argmax(dn))] - wl[int(np.argmax(en))])
    centroid = float((wl * dn).sum() - (wl * en).sum())
    return angle, nrmse, peak, centroid


def _excitation_depth_cm(mu: float, length: float) -> float:
    """Mean depth of Beer-Lambert absorption over a path of ``length`` with attenuation ``mu``."""
    if mu * length < 1e-6:
        return 0.5 * length
    return 1.0 / mu - length * math.exp(-mu * length) / (-math.expm1(-mu * length))


def mean_launched_energy(ki) -> float:
    """Mean energy of a launched photon, in units of hc / 1 nm (1 / wavelength in nm)."""
    if ki.source_line >= 0:
        return float(ki.inv_wavelength[ki.source_line])
    p = source_distribution(ki)
    return float((p * ki.inv_wavelength[: p.size]).sum())


def energy_checks(scene, result, ki) -> list[Check]:
    """Ledger closure, detected energy, Stokes loss and quantum-yield checks.

    A path-fluorescence result has no ledgers or fluorophore tallies (that estimator does not follow the light's
    fate), so only its detected-energy checks apply."""
    out = []
    forward = bool(result.ledger)
    if forward:
        out += _ledger_checks(result)
    e0 = mean_launched_energy(ki)
    step = scene.spectral_grid.step_nm
    for name, det in result.detectors.items():
        # photon energy per bin: the bin centre's, except that elastic light from a line source keeps the line's
        inv = 1.0 / np.asarray(det.wavelength_nm)
        total_pn = np.asarray(det.photons_per_nm)
        fluor_pn = np.asarray(det.fluorescence_photons_per_nm)
        if ki.source_line >= 0:
            elastic = total_pn - fluor_pn
            energy = (fluor_pn * inv + elastic * ki.inv_wavelength[ki.source_line]) * step / e0
            per_photon = np.where(total_pn > 0, energy / np.where(total_pn > 0, total_pn * step, 1.0), inv / e0)
        else:
            energy = total_pn * inv * step / e0
            per_photon = inv / e0
        err = np.sqrt(((np.asarray(det.photons_per_nm_stderr) * step * per_photon) ** 2).sum())
        if not forward:  # the band total's own error (paths add to several bins)
            err = det.total_stderr * float(np.max(per_photon))
        total = float(energy.sum())
        out.append(Check(name=f"detector '{name}': detected energy <= emitted energy", passed=total <= 1 + N_SIGMA * err,
                         value=total, stderr=float(err), threshold=f"<= 1 + {N_SIGMA:g} sigma (fraction of the energy "
                                                                   "the light emitted)"))
    for name, cam in getattr(result, "cameras", {}).items():
        total, err = cam.energy_fraction, cam.energy_fraction_stderr
        out.append(Check(name=f"camera '{name}': detected energy <= emitted energy", passed=total <= 1 + N_SIGMA * err,
                         value=total, stderr=err, threshold=f"<= 1 + {N_SIGMA:g} sigma (fraction of the energy the "
                                                            "light emitted)"))
    if not forward:
        return out
    sl, sl_se = result.energy_ledger["stokes_loss"], result.energy_ledger_stderr["stokes_loss"]
    allowance = anti_stokes_allowance(ki, result)
    out.append(Check(name="Stokes loss is non-negative", passed=sl >= -allowance - N_SIGMA * sl_se, value=sl,
                     stderr=sl_se, threshold=(f">= -{N_SIGMA:g} sigma" if allowance == 0 else
                                              f">= -{N_SIGMA:g} sigma - {allowance:.3g} (the most that emission "
                                              "bluer than the absorbed light could gain)")))
    for f in scene.medium.fluorophores:
        t = result.fluorophores[f.name]
        excess = t.emitted - f.quantum_yield * t.absorbed
        err = math.hypot(t.emitted_stderr, f.quantum_yield * t.absorbed_stderr)
        out.append(Check(name=f"fluorophore '{f.name}': emitted <= quantum yield x absorbed",
                         passed=excess <= N_SIGMA * err, value=excess, stderr=err,
                         threshold=f"emitted - QY * absorbed <= {N_SIGMA:g} sigma"))
    return out


def anti_stokes_allowance(ki, result) -> float:
    """Upper bound (fraction of launched energy) on a negative Stokes loss from emission bluer than the source.

    Summed over a photon's history, its Stokes loss telescopes to its launched energy minus the energy of its last
    emission, and that emission's bin is drawn from the emitting fluorophore's spectrum whatever came before; so
    the loss is at least -(photons that fluoresced) x max_i sum_m f_i(m) max(0, e_m - e_source,min). Emission events
    (with 4 standard errors) bound the photons that fluoresced. 0 when no emitting bin is bluer than the reddest
    source photon, the usual case.
    """
    nf = ki.quantum_yield.shape[0]
    if nf == 0 or not result.fluorophores:
        return 0.0
    nb = ki.source_cdf.shape[0]
    energy = ki.inv_wavelength[:nb]
    e_source = float(ki.inv_wavelength[source_indices(ki)].min())
    f = emission_distributions(ki)
    gain = max(float((f[i] * np.maximum(energy - e_source, 0.0)).sum()) for i in range(nf) if ki.quantum_yield[i] > 0) \
        if np.any(ki.quantum_yield > 0) else 0.0
    if gain <= 0:
        return 0.0
    emitted = sum(t.emitted + N_SIGMA * t.emitted_stderr for t in result.fluorophores.values())
    return emitted * gain / mean_launched_energy(ki)


def _ledger_checks(result) -> list[Check]:
    out = []
    keys = [k for k in result.ledger if k != "fluorescence_escaped"]
    s = sum(result.ledger[k] for k in keys)
    out.append(Check(name="photon ledger closes", passed=abs(s - 1) <= LEDGER_TOLERANCE, value=s, stderr=0.0,
                     threshold=f"|sum - 1| <= {LEDGER_TOLERANCE:g}"))
    keys = [k for k in result.energy_ledger if k != "fluorescence_escaped"]
    s = sum(result.energy_ledger[k] for k in keys)
    out.append(Check(name="energy ledger closes", passed=abs(s - 1) <= LEDGER_TOLERANCE, value=s, stderr=0.0,
                     threshold=f"|sum - 1| <= {LEDGER_TOLERANCE:g}"))
    return out


def _attenuation(mu_a: np.ndarray, mu_s_reduced: np.ndarray, length: float) -> np.ndarray:
    """Attenuation coefficient (cm^-1) of the inner-filter estimate over the distance ``length``, per bin.

    Beer-Lambert's mu_a where light crosses ``length`` in under one transport mean free path, else the diffusion
    approximation's mu_eff = sqrt(3 mu_a (mu_a + mu_s')) (a point source's fluence falls as exp(-mu_eff r) / r in
    a diffusive medium; Ishimaru 1978, Farrell, Patterson & Wilson 1992). A first-order estimate: it ignores light
    guided in the walls and the finite size of the sample (docs/validation.md has where it misses).
    """
    diffusive = mu_s_reduced * length > 1.0
    return np.where(diffusive, np.sqrt(3.0 * mu_a * (mu_a + mu_s_reduced)), mu_a)


def _face_distance(ki, face_code: int, wavelength_index: int) -> float:
    """Distance (cm) from the mean excitation point on the beam axis to the plane of a detector's face."""
    axis = face_code >> 1
    lo, hi = ki.inner_lo[axis], ki.inner_hi[axis]
    entry_axis = ki.entry_face >> 1
    span = ki.inner_hi[entry_axis] - ki.inner_lo[entry_axis]
    d = ki.src_dir
    path = span / max(abs(d[entry_axis]), 1e-6)
    mu_t = float(ki.mu_t[wavelength_index])
    p_s = float(ki.interact_cdf[wavelength_index, 0])
    mu_a = mu_t * (1.0 - p_s)
    mu_s_reduced = mu_t * p_s * (1.0 - float(ki.g[wavelength_index]))
    if mu_s_reduced * path > 1.0 and mu_a > 0:
        # diffusive excitation: absorbed around one transport mean free path in, then falling as exp(-mu_eff z)
        mu_eff = math.sqrt(3.0 * mu_a * (mu_a + mu_s_reduced))
        depth = min(1.0 / mu_s_reduced + _excitation_depth_cm(mu_eff, float(path)), float(path))
    else:
        depth = _excitation_depth_cm(mu_t, float(path))
    start = ki.src_pos.copy()
    start[entry_axis] = ki.inner_lo[entry_axis] if d[entry_axis] > 0 else ki.inner_hi[entry_axis]
    point = start + depth * d
    if not np.isfinite(lo) or not np.isfinite(hi):
        return 0.0
    plane = hi if face_code & 1 else lo
    return float(abs(plane - point[axis]))


def spectral_checks(scene, result, ki, rng_seed: int) -> tuple[list[SpectralAgreement], list[str]]:
    """Spectral agreement of every detector's fluorescence with each dye's measured emission."""
    out, notes = [], []
    fls = scene.medium.fluorophores
    if not fls:
        return out, notes
    wl = scene.spectral_grid.centres_nm
    step = scene.spectral_grid.step_nm
    n = result.provenance.photons
    # total absorption (background and fluorophores) and reduced scattering on the grid's bins
    mu_a = ki.mu_a[: wl.size]
    mu_s_reduced = (ki.mu_s * (1.0 - ki.g))[: wl.size]
    rng = np.random.default_rng(rng_seed)
    excitation_index = ki.source_line if ki.source_line >= 0 else int(np.searchsorted(ki.source_cdf, 0.5))
    forward = result.provenance.estimator == "forward"
    emission = emission_distributions(ki)
    for det in scene.face_detectors:
        spd = result.detectors[det.name]
        for i, f in enumerate(fls):
            if forward:
                per_nm = (spd.fluorescence_by_fluorophore.get(f.name) if len(fls) > 1
                          else spd.fluorescence_photons_per_nm)
                counts = np.rint(np.asarray(per_nm) * n * step)
                total = int(counts.sum())
                def replicate(counts=counts):
                    return rng.poisson(counts).astype(float)

                def noisy_shape(shape, total=total):
                    return rng.poisson(shape * total).astype(float)
            else:
                if len(fls) > 1:
                    notes.append(f"detector '{det.name}', '{f.name}': the path-fluorescence estimator does not split "
                                 "the detected fluorescence by fluorophore; spectral agreement not assessed")
                    continue
                counts = np.asarray(spd.fluorescence_photons_per_nm) * step
                se = np.asarray(spd.fluorescence_photons_per_nm_stderr) * step
                # effective number of counts: (mean / stderr)^2 of the band total
                total_se = spd.fluorescence_total_stderr
                total = round((counts.sum() / total_se) ** 2) if counts.sum() > 0 and total_se > 0 else 0
                rel = np.divide(se, counts, out=np.zeros_like(se), where=counts > 0)

                def replicate(counts=counts, se=se):
                    return counts + se * rng.standard_normal(counts.size)

                def noisy_shape(shape, rel=rel):
                    return shape * (1 + rel * rng.standard_normal(shape.size))
            if total < MIN_COUNTS:
                notes.append(f"detector '{det.name}', '{f.name}': {total} fluorescence photons detected, fewer than "
                             f"{MIN_COUNTS}; spectral agreement not assessed (run more photons)")
                continue
            e = emission[i]
            angle, nrmse, peak, centroid = _metrics(counts, e, wl)
            boot = np.array([_metrics(replicate(), e, wl) for _ in range(BOOTSTRAP_REPLICATES)])
            sd = boot.std(axis=0, ddof=1)
            shape = e / e.sum()
            floor = np.array([_angle(noisy_shape(shape), shape) for _ in range(BOOTSTRAP_REPLICATES)])
            length = _face_distance(ki, scene.face_index(det.face), excitation_index)
            filtered = e * np.exp(-_attenuation(mu_a, mu_s_reduced, length) * length)
            if filtered.sum() > 0:
                expected_shift = float((wl * filtered).sum() / filtered.sum() - (wl * e).sum() / e.sum())
                expected_angle = _angle(filtered, e)
            else:
                expected_shift, expected_angle = 0.0, 0.0
            tol_shift = N_SIGMA * sd[3] + 0.5 * abs(expected_shift) + 0.5 * step
            tol_angle = expected_angle + float(floor.mean() + N_SIGMA * floor.std(ddof=1)) + 1.0
            passed = abs(centroid - expected_shift) <= tol_shift and angle <= tol_angle
            out.append(SpectralAgreement(
                detector=det.name, fluorophore=f.name, counts=total,
                spectral_angle_deg=angle, spectral_angle_deg_stderr=float(sd[0]),
                spectral_angle_noise_floor_deg=float(floor.mean()), nrmse=nrmse, nrmse_stderr=float(sd[1]),
                peak_shift_nm=peak, peak_shift_nm_stderr=float(sd[2]), centroid_shift_nm=centroid,
                centroid_shift_nm_stderr=float(sd[3]), expected_centroid_shift_nm=expected_shift,
                expected_spectral_angle_deg=expected_angle, passed=passed,
                threshold=(f"|centroid shift - expected| <= {N_SIGMA:g} sigma + half the expected shift + half a "
                           f"bin (= {tol_shift:.3g} nm) and spectral angle <= expected inner-filter angle + noise "
                           f"floor (mean + {N_SIGMA:g} sd) + 1 deg (= {tol_angle:.3g} deg)"),
            ))
    return out, notes


def run_checks(scene, result, ki=None) -> Checks:
    """All checks of ``result`` (a :class:`~simulator.result.SimulationResult` of ``scene``)."""
    from .lower import lower_scene

    ki = ki if ki is not None else lower_scene(scene)
    energy = energy_checks(scene, result, ki)
    spectral, notes = spectral_checks(scene, result, ki, rng_seed=scene.seed)

    return Checks(passed=all(c.passed for c in energy) and all(s.passed for s in spectral), energy=energy,
                  spectral=spectral, notes=notes)
