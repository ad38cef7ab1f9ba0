"""The installed fluorosim version (a leaf: the package, the application and ``/health`` read it)."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("fluorosim")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0+unknown"
