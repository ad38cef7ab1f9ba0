"""Numba kernels of fluorosim.

Everything under this package is ``@njit`` code over arrays and scalars: no pydantic, dicts, I/O or mutable
module globals (numba freezes globals at compile time). Closed choices are integer codes defined in
:mod:`simulator.kernels.codes`.

Modules
-------
rng
    xoshiro256+ generator whose state lives in a 4-element ``uint64`` array.
sampling
    Pure sampling helpers that take uniform numbers ``u`` (free paths, Henyey-Greenstein, Fresnel,
    discrete CDFs, isotropic and disk sampling).
geometry
    Ray-box distances for the unified slab / cuvette geometry.
transport
    The forward photon-transport loop and its parallel chunk entry point.
"""
