"""fluorosim's HTTP service: spectra queries, and simulation and calibration jobs kept in the database.

Start it with ``fluorosim serve`` (docs/service.md); from Python, :func:`create_app` gives the ASGI application.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("fluorosim")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0+unknown"


def create_app(settings=None):
    """The FastAPI application (see :func:`service.app.create_app`)."""
    from .app import create_app as _create

    return _create(settings)


__all__ = ["__version__", "create_app"]
