"""fluorosim's HTTP service: spectra queries, and simulation and calibration jobs kept in the database.

Start it with ``fluorosim serve`` (docs/service.md); from Python, :func:`create_app` gives the ASGI application.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .version import __version__

if TYPE_CHECKING:
    from fastapi import FastAPI

    from .settings import Settings


def create_app(settings: Settings | None = None) -> FastAPI:
    """The FastAPI application (see :func:`service.app.create_app`)."""
    # start-up laziness: `import service` (its version, `fluorosim serve`) does not load FastAPI and the simulator
    from .app import create_app as _create

    return _create(settings)


__all__ = ["__version__", "create_app"]
