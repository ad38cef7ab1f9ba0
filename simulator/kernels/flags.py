"""The one place where numba compilation flags are set.

``fastmath`` is deliberately off: its ``nnan``/``ninf`` flags may delete the NaN/inf guards of the transport
loop and ``reassoc`` would change summation order between builds.
"""

JIT = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}
"""Options for serial kernels and helpers."""

JIT_PARALLEL = {**JIT, "parallel": True}
"""Options for the chunk-parallel entry point."""
