"""Shipped records stay what scenes get: :class:`PinnedRepository` resolves an id named without a version to
its shipped version where the id is shipped (version 1, ``shipped`` true), even when a newer version was
imported; a scene that wants the newer one names ``dye_version``. User records (ids not shipped) resolve to
their newest version, as before."""

from __future__ import annotations

from spectra_db import RecordNotFound, SpectraRepository
from spectra_db.schemas import RecordPublic


class PinnedRepository(SpectraRepository):
    """The repository of ``repo``'s database whose :meth:`get` without a version gives a shipped id's shipped
    version; everything else is :class:`SpectraRepository`'s."""

    def __init__(self, repo: SpectraRepository):
        super().__init__(repo.engine)

    def get(self, record_id: str, version: int | None = None) -> RecordPublic:
        """The record: ``version``, else the shipped version of a shipped id, else the newest."""
        if version is None:
            try:
                first = super().get(record_id, 1)
            except RecordNotFound:
                first = None
            if first is not None and first.shipped:
                return first
        return super().get(record_id, version)


def is_shipped(repo: SpectraRepository, record_id: str) -> bool:
    """Whether ``record_id`` is a shipped record's id."""
    try:
        return repo.get(record_id, 1).shipped
    except RecordNotFound:
        return False
