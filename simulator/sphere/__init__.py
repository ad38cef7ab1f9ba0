"""Integrating-sphere measurements (IAD ``.rxt`` files): reader, sphere readings of simulated slabs, posteriors.

Public API
----------
read_rxt(path) -> RxtFile; parse_rxt(text) -> RxtFile
simulate_readings(instrument, mu_a_per_cm, mu_s_per_cm, g, ...) -> Simulated
invert(rxt, noise=NoiseModel(), settings=Settings()) -> summary dict
invert_file(path, out_dir=None, ...) -> summary dict (and the output files)

See ``docs/sphere.md``. Names are imported lazily (as in :mod:`simulator.calibration`), so that the command
line's start-up does not pay for iadpython, scipy and emcee unless it inverts a file.
"""

from importlib import import_module

_EXPORTS = {
    "Simulated": "forward", "simulate_readings": "forward",
    "NoiseModel": "inverse", "Settings": "inverse", "SphereInversionError": "inverse", "invert": "inverse",
    "invert_file": "inverse",
    "Instrument": "rxt", "RxtError": "rxt", "RxtFile": "rxt", "Sphere": "rxt", "parse_rxt": "rxt",
    "read_rxt": "rxt",
    "write_outputs": "report",
}

__all__ = ["Instrument", "NoiseModel", "RxtError", "RxtFile", "Settings", "Simulated", "Sphere",
           "SphereInversionError", "invert", "invert_file", "parse_rxt", "read_rxt", "simulate_readings",
           "write_outputs"]


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
