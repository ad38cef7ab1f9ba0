"""fluorosim's spectral Monte Carlo photon simulator.

Public API
----------
simulate(scene, *, photons=None, seed=None, threads=None, progress=None) -> SimulationResult
load_scene(source) -> Scene
warmup() -> float
Scene, SimulationResult

Example
-------
>>> from simulator import simulate
>>> r = simulate("examples/mcml_slab.json", photons=10_000)   # doctest: +SKIP
>>> r.ledger["R_diffuse"]                                      # doctest: +SKIP
"""

from .api import load_scene, simulate, warmup
from .result import SimulationResult
from .scene import Scene

__all__ = ["Scene", "SimulationResult", "load_scene", "simulate", "warmup"]
