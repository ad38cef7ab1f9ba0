"""Errors of the spectra database (their message is meant for users).

A leaf module: the importers, the migrations and the repository raise these, and none of them needs another to
name them.
"""

from __future__ import annotations


class SpectraError(Exception):
    """Base class of the database's errors (their message is meant for users)."""


class RecordNotFound(SpectraError, LookupError):
    """No record with that id (or version)."""


class RecordExists(SpectraError):
    """A record with that id exists and no new version was asked for."""


class SpectrumNotFound(SpectraError, LookupError):
    """The record has no spectrum of that role (or variant)."""


class DatabaseTooNew(SpectraError):
    """The database was migrated by a newer fluorosim."""


class SpectrumFileError(SpectraError, ValueError):
    """A spectrum file that cannot be imported; the message names the file, row and rule."""
