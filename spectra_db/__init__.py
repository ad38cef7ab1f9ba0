"""fluorosim's spectra database: measured dye, protein and solvent spectra with provenance.

Public API
----------
SpectraRepository(engine=None)
    Queries and writes (``list_records``, ``get``, ``spectrum``, ``add``); all SQL lives in :mod:`.repository`.
get_engine(url=None)
    The engine for ``$FLUOROSIM_DATABASE_URL`` (default: an SQLite file in the user's data directory), created,
    migrated and seeded on first use.
resample(wavelength_nm, values, grid_nm)
    Linear interpolation onto a grid, zero outside the measured range.
"""

from .engine import default_url, get_engine
from .errors import DatabaseTooNew, RecordExists, RecordNotFound, SpectraError, SpectrumNotFound
from .repository import SpectraRepository
from .resample import resample

__all__ = ["DatabaseTooNew", "RecordExists", "RecordNotFound", "SpectraError", "SpectraRepository",
           "SpectrumNotFound", "default_url", "get_engine", "resample"]
