"""fluorosim's spectral Monte Carlo photon simulator.

Public API
----------
simulate(scene, *, photons=None, seed=None, threads=None, progress=None, runner=None) -> SimulationResult
load_scene(source, repository=None) -> Scene   (resolves dye / solvent references, then validates)
warmup() -> float
Scene, SimulationResult

The layers, the path of a scene and where each kind of change goes: docs/architecture.md.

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
