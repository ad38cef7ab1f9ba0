"""Scenes by id: fluorophores named by ``dye`` and media named by ``solvent`` are filled in from the spectra database.

:func:`resolve_references` runs on the raw scene before it is validated: :func:`simulator.load_scene` and
:func:`simulator.simulate` call it through :func:`validate_scene` with the default database, the service with its
own repository. Validating a :class:`~simulator.scene.Scene` never opens a database: a scene that still holds a
reference is refused, naming the field. :func:`resolve_references` looks the records up (newest version unless
``dye_version`` / ``solvent_version`` is given), resamples their spectra onto
the scene's spectral grid by linear interpolation (zero outside the measured range), and writes them inline, so
the validated scene, its hash and its JSON hold exactly what is simulated (the grid points plus the measured points
inside the grid, so a coarse grid keeps the measured shape). ``records_used`` lists every record,
version, role and variant taken, with its measured range; the simulation result carries it in its provenance and
warns when a wavelength the simulation uses falls outside a measured range.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
from pydantic import ValidationError
from pydantic_core import InitErrorDetails, PydanticCustomError

from spectra_db import SpectraError, SpectraRepository, resample
from spectra_db.importers import relative_to_extinction

from .scene import SPECTRUM_KEYS, Scene, SpectralGrid, has_references
from .spectral import on_grid

__all__ = ["has_references", "resolve_references", "validate_scene"]


def _grid_points(data: dict) -> np.ndarray | None:
    try:
        grid = SpectralGrid.model_validate(data.get("spectral_grid") or {})
    except ValueError:
        return None  # the scene's own validation reports the grid
    points = [grid.edges_nm[0], grid.edges_nm[-1], *grid.centres_nm]
    src = data.get("source")
    if isinstance(src, dict) and isinstance(src.get("wavelength_nm"), (int, float)):
        points.append(float(src["wavelength_nm"]))
    return np.unique(np.asarray(points, dtype=float))


def _reference_wavelength(data: dict, points: np.ndarray) -> float:
    src = data.get("source")
    if isinstance(src, dict) and isinstance(src.get("wavelength_nm"), (int, float)):
        return float(src["wavelength_nm"])
    return float(0.5 * (points[0] + points[-1]))


def resolve_references(data: dict, repository=None) -> dict:
    """Return a copy of the raw scene ``data`` with dye and solvent references replaced by inline spectra.

    Raises
    ------
    ValueError
        Naming the field: an unknown id or version, a variant that does not exist, or a value the record lacks
        (quantum yield, extinction scale) that the scene must supply.
    """
    points = _grid_points(data)
    if points is None:
        return data
    data = copy.deepcopy(data)
    repo = repository or SpectraRepository()
    used = list(data.get("records_used") or [])
    medium = data["medium"]

    def spectrum(record_id, role, variant, version, field):
        try:
            s = repo.spectrum(record_id, role, variant=variant, version=version)
        except SpectraError as exc:
            raise ValueError(f"{field}: {exc}") from None
        used.append({"field": field, "id": record_id, "version": version, "role": role, "variant": s.variant,
                     "range_nm": list(s.range_nm), "units": s.units, "license": s.license})
        return s

    for i, f in enumerate(medium.get("fluorophores") or []):
        if not isinstance(f, dict) or f.get("dye") is None or all(k in f for k in SPECTRUM_KEYS):
            continue
        field = f"medium.fluorophores.{i}"
        dye = f["dye"]
        try:
            rec = repo.get(str(dye), f.get("dye_version"))
        except SpectraError as exc:
            raise ValueError(f"{field}.dye: {exc}") from None
        if rec.kind not in ("protein", "dye"):
            raise ValueError(f"{field}.dye: '{dye}' is a {rec.kind}, not a fluorophore")
        if f.get("quantum_yield") is None and rec.quantum_yield is None:
            raise ValueError(f"{field}: the database has no quantum yield for '{dye}'; give 'quantum_yield' (0 to 1)")
        exc_s = spectrum(rec.id, "excitation", None, rec.version, f"{field}.extinction")
        override = f.get("extinction_peak_per_M_per_cm")
        peak_nm = rec.extinction_peak_nm
        try:
            if exc_s.units == "relative":
                peak = override if override is not None else rec.extinction_peak_per_M_per_cm
                if peak is None:
                    raise ValueError(f"{field}: the database has only a relative excitation spectrum and no peak "
                                     f"extinction for '{dye}'; give 'extinction_peak_per_M_per_cm'")
                eps = relative_to_extinction(exc_s.wavelength_nm, exc_s.values, float(peak), peak_nm)
            elif override is not None:
                eps = relative_to_extinction(exc_s.wavelength_nm, exc_s.values, float(override), peak_nm)
            else:
                eps = np.asarray(exc_s.values)
        except SpectraError as exc:
            raise ValueError(f"{field}: '{dye}': {exc}") from None
        em_s = spectrum(rec.id, "emission", None, rec.version, f"{field}.emission")
        ex_points, eps_grid = on_grid(exc_s.wavelength_nm, eps, points, resample)
        em_points, em_grid = on_grid(em_s.wavelength_nm, em_s.values, points, resample)
        f.setdefault("name", rec.id)
        if f.get("quantum_yield") is None:
            f["quantum_yield"] = rec.quantum_yield
        f["dye_version"] = rec.version
        f["extinction"] = {"wavelength_nm": ex_points.tolist(), "per_M_per_cm": eps_grid.tolist()}
        f["emission"] = {"wavelength_nm": em_points.tolist(), "relative": em_grid.tolist()}

    solvent = medium.get("solvent")
    if solvent is not None and medium.get("solvent_absorption_per_cm") is None:
        try:
            rec = repo.get(str(solvent), medium.get("solvent_version"))
        except SpectraError as exc:
            raise ValueError(f"medium.solvent: {exc}") from None
        if rec.kind != "solvent":
            raise ValueError(f"medium.solvent: '{solvent}' is a {rec.kind}, not a solvent")
        medium["solvent_version"] = rec.version
        ab = spectrum(rec.id, "absorption", medium.get("solvent_absorption_variant"), rec.version,
                      "medium.solvent_absorption_per_cm")
        medium["solvent_absorption_variant"] = ab.variant
        ab_points, mu = on_grid(ab.wavelength_nm, ab.values, points, resample)
        medium["solvent_absorption_per_cm"] = {"wavelength_nm": ab_points.tolist(), "values": mu.tolist()}
        geometry = data.get("geometry")
        if isinstance(geometry, dict) and geometry.get("n_medium") is None:
            n_s = spectrum(rec.id, "refractive_index", None, rec.version, "geometry.n_medium")
            at = _reference_wavelength(data, points)
            n, outside = resample(n_s.wavelength_nm, n_s.values, [at])
            if outside[0] or not math.isfinite(n[0]) or n[0] < 1.0:
                raise ValueError(f"geometry.n_medium: the refractive index of '{solvent}' is measured over "
                                 f"{n_s.range_nm[0]:g}-{n_s.range_nm[1]:g} nm, not at {at:g} nm; give 'n_medium'")
            geometry["n_medium"] = round(float(n[0]), 6)
            used[-1]["at_nm"] = at
    data["records_used"] = used
    return data


def validate_scene(data: dict[str, Any], repository: SpectraRepository | None = None) -> Scene:
    """Resolve the dye and solvent references of the raw scene ``data`` (with ``repository``, default the
    configured spectra database; none is opened when the scene has no reference) and validate it.

    Raises
    ------
    pydantic.ValidationError
        The scene is invalid, or a reference cannot be resolved (the lookup's message names the field, as every
        validation error does).
    """
    if has_references(data):
        try:
            data = resolve_references(data, repository)
        except ValueError as exc:
            detail = InitErrorDetails(type=PydanticCustomError("value_error", "Value error, {error}",
                                                               {"error": str(exc)}), loc=(), input=data)
            raise ValidationError.from_exception_data("Scene", [detail]) from None
    return Scene.model_validate(data)
