"""Errors of fluorosim, and the one way invalid input is reported: ``field: message (got value)``.

A leaf module (it imports only pydantic): the command lines (:mod:`simulator.clitools`), the HTTP service's error
handlers and its job validation (:mod:`service.errors`, :mod:`service.jobs`) all flatten pydantic's validation
errors with :func:`flatten_validation_errors`, so that a bad scene reads the same on a terminal (exit status 2)
and in an HTTP 422 body.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any, NamedTuple

from pydantic import ValidationError


class FluorosimError(Exception):
    """Base class of fluorosim's own errors; the message is meant for users (it names the field and the limit)."""


UNION_TAGS = ("number", "spectrum", "power_law", "face_detector", "camera", "record_id")
"""Tags of the scene's number-or-spectrum, detector and responsivity unions (:mod:`simulator.scene` tags its unions
with these names)."""

LOCATION_TAGS = frozenset({"slab", "cuvette", *UNION_TAGS})
"""Union tags pydantic puts into error locations (the geometry's ``kind`` and :data:`UNION_TAGS`); dropped so that
a location reads as the field's path."""

MAX_SHOWN = 60
"""An offending value is quoted after the message when its ``repr`` is at most this long (and it is no object or
list)."""


class FieldProblem(NamedTuple):
    """One problem with the input: the dotted path of the field (``""``: the input as a whole) and the message,
    which ends with the offending value when it is short."""

    field: str
    message: str

    @property
    def line(self) -> str:
        """``field: message`` (just the message when there is no field): one line of a command line's error."""
        return f"{self.field}: {self.message}" if self.field else self.message

    def item(self) -> dict[str, str]:
        """``{"field", "message"}``: one entry of the ``errors`` list of an HTTP error body."""
        return {"field": self.field, "message": self.message}


def location(parts: Iterable[Any], drop: Iterable[str] = LOCATION_TAGS) -> str:
    """The dotted path of an error location, union tags (``drop``) left out."""
    tags = frozenset(drop)
    return ".".join(str(p) for p in parts if not (isinstance(p, str) and p in tags))


def problem_message(error: Mapping[str, Any]) -> str:
    """The message of one pydantic error: pydantic's ``Value error, `` prefix dropped, the offending value
    appended as `` (got VALUE)`` when it is a short scalar."""
    msg = str(error.get("msg", "invalid")).removeprefix("Value error, ")
    value = error.get("input")
    if value is not None and not isinstance(value, (dict, list)):
        text = repr(value)
        if len(text) <= MAX_SHOWN:
            msg = f"{msg} (got {text})"
    return msg


def flatten_validation_errors(errors: ValidationError | Iterable[Mapping[str, Any]], prefix: str = "", *,
                              drop: Iterable[str] = LOCATION_TAGS) -> list[FieldProblem]:
    """One :class:`FieldProblem` per pydantic error, in pydantic's order.

    Parameters
    ----------
    errors : pydantic.ValidationError or iterable of error dicts
        A validation error, or its ``errors()`` (e.g. those of FastAPI's ``RequestValidationError``).
    prefix : str
        Put in front of every field path (``"spec"``: the errors of a model validated inside a request body).
    drop : iterable of str
        Location parts left out of the path (default the scene's union tags, :data:`LOCATION_TAGS`).

    Returns
    -------
    list of FieldProblem
        ``field`` is the dotted path, ``message`` reads ``message (got value)``; ``str`` them with ``.line``.
    """
    if isinstance(errors, ValidationError):
        errors = errors.errors(include_url=False)
    tags = frozenset(drop)
    out = []
    for e in errors:
        loc = location(e.get("loc", ()), tags)
        out.append(FieldProblem(".".join(p for p in (prefix, loc) if p), problem_message(e)))
    return out
