"""Dotted paths into a scene: reading and setting the numeric field a calibration parameter stands for.

A path names a field of the scene's JSON form, e.g. ``medium.fluorophores.0.concentration_M`` (list items by
index, or by their ``name``: ``medium.fluorophores.EGFP.concentration_M``) or ``medium.scattering_per_cm``. The
leaf must be a number; a power law ``{"at_500nm_per_cm", "power"}`` stands for its scale ``at_500nm_per_cm``
(``...scattering_per_cm.power`` names the exponent). Tabulated spectra cannot be calibrated by a single number.
"""

from __future__ import annotations

import copy
from typing import Any


class PathError(ValueError):
    """A parameter path that does not name a numeric field of the scene."""


NOT_CALIBRATABLE = {
    ("photons",): "is a Monte Carlo setting, not a property of the sample",
    ("seed",): "is a Monte Carlo setting, not a property of the sample",
    ("chunk_photons",): "is a Monte Carlo setting, not a property of the sample",
    ("max_interactions_per_photon",): "is a Monte Carlo setting, not a property of the sample",
    ("max_fluorescence_events",): "is a Monte Carlo setting, not a property of the sample",
    ("spectral_grid",): "defines the bins the data are compared in; it cannot change during a calibration",
    ("medium", "fluorophores", "*", "extinction_peak_per_M_per_cm"): (
        "only rescales the database spectrum when the scene is resolved (it has no effect afterwards); "
        "calibrate the concentration instead"),
    ("medium", "fluorophores", "*", "dye_version"): "names a database record, not a number to calibrate",
    ("medium", "solvent_version"): "names a database record, not a number to calibrate",
}
"""Numeric fields that a calibration parameter may not name, and why."""


def _refused(keys: list[str | int]) -> str | None:
    for pattern, why in NOT_CALIBRATABLE.items():
        if len(keys) >= len(pattern) and all(p == "*" or p == k for p, k in zip(pattern, keys, strict=False)):
            return why
    return None


def _describe(node: Any) -> str:
    if isinstance(node, dict):
        if "wavelength_nm" in node:
            return "a tabulated spectrum"
        return f"an object with keys {sorted(node)}"
    if isinstance(node, list):
        return f"a list of {len(node)} items"
    if node is None:
        return "null (not set in the scene)"
    return f"a {type(node).__name__} ({node!r})"


def resolve_path(scene: dict, path: str) -> list[str | int]:
    """The canonical key sequence of ``path`` in the scene dict ``scene`` (its JSON form).

    Parameters
    ----------
    scene : dict
        The validated scene's ``model_dump(mode="json")``.
    path : str
        Dotted path.

    Returns
    -------
    list of str or int
        Keys and list indices from the root to a numeric leaf (a power law resolves to its ``at_500nm_per_cm``).

    Raises
    ------
    PathError
        When a step does not exist or the leaf is not a number; the message names the step.
    """
    if not path or any(not part for part in path.split(".")):
        raise PathError(f"'{path}' is not a dotted path such as 'medium.fluorophores.0.concentration_M'")
    keys: list[str | int] = []
    node: Any = scene
    done = ""
    for part in path.split("."):
        where = done or "the scene"
        if isinstance(node, list):
            if part.lstrip("-").isdigit():
                i = int(part)
                if not 0 <= i < len(node):
                    raise PathError(f"'{path}' does not exist: {where} has {len(node)} items (indices 0 to "
                                    f"{len(node) - 1}), not {i}")
            else:
                names = [item.get("name") for item in node if isinstance(item, dict)]
                if part not in names:
                    raise PathError(f"'{path}' does not exist: {where} has no item named '{part}' "
                                    f"(names: {names})")
                i = names.index(part)
            keys.append(i)
            node = node[i]
        elif isinstance(node, dict):
            if part not in node:
                raise PathError(f"'{path}' does not exist: {where} has no field '{part}' (fields: "
                                f"{sorted(node)})")
            keys.append(part)
            node = node[part]
        else:
            raise PathError(f"'{path}' does not exist: {where} is {_describe(node)}, which has no field '{part}'")
        done = f"{done}.{part}" if done else part
    why = _refused(keys)
    if why:
        raise PathError(f"'{path}' {why}")
    if isinstance(node, dict) and "at_500nm_per_cm" in node:
        keys.append("at_500nm_per_cm")
        node = node["at_500nm_per_cm"]
    if isinstance(node, bool) or not isinstance(node, (int, float)):
        raise PathError(f"'{path}' is {_describe(node)}; a parameter must name a number (or a power law, which "
                        "stands for its at_500nm_per_cm)")
    return keys


def canonical(keys: list[str | int]) -> str:
    """Dotted form of a key sequence."""
    return ".".join(str(k) for k in keys)


def get_value(scene: dict, keys: list[str | int]) -> float:
    """The number at ``keys``."""
    node: Any = scene
    for k in keys:
        node = node[k]
    return float(node)


def with_values(scene: dict, assignments: list[tuple[list[str | int], float]]) -> dict:
    """A deep copy of ``scene`` with each ``(keys, value)`` set."""
    out = copy.deepcopy(scene)
    for keys, value in assignments:
        node: Any = out
        for k in keys[:-1]:
            node = node[k]
        node[keys[-1]] = float(value)
    return out
