"""Errors the service answers with, and their JSON form: ``{"detail": str, "errors": [{"field", "message"}]}``.

Invalid input is 422 with one item per problem, naming the field by its dotted path (as the command line does,
:func:`simulator.clitools.format_validation_error`) and the limit it broke.
"""

from __future__ import annotations

from typing import Any

from pydantic import ValidationError


class ServiceError(Exception):
    """An error with an HTTP status, a message and optional per-field problems and headers."""

    status_code = 400

    def __init__(self, detail: str, errors: list[dict[str, str]] | None = None, *, status_code: int | None = None,
                 headers: dict[str, str] | None = None):
        super().__init__(detail)
        self.detail = detail
        self.errors = errors or []
        if status_code is not None:
            self.status_code = status_code
        self.headers = headers or {}

    def body(self) -> dict[str, Any]:
        """The JSON body."""
        return {"detail": self.detail, "errors": self.errors}


class InputError(ServiceError):
    """Invalid input (422)."""

    status_code = 422


class NotFound(ServiceError):
    """Unknown id (404)."""

    status_code = 404


class Conflict(ServiceError):
    """The resource is not in a state that allows the request (409)."""

    status_code = 409


class Busy(ServiceError):
    """The queue is full or the service is starting (429 / 503, with ``Retry-After``)."""

    status_code = 429


def _loc(parts) -> str:
    from simulator.clitools import LOCATION_TAGS

    return ".".join(str(p) for p in parts if not (isinstance(p, str) and p in LOCATION_TAGS))


def validation_items(exc: ValidationError, prefix: str = "") -> list[dict[str, str]]:
    """One ``{"field", "message"}`` per pydantic error: the dotted path (union tags dropped, ``prefix`` put in
    front), the message and the offending value when short, as :func:`simulator.clitools.format_validation_error`
    writes them."""
    items = []
    for e in exc.errors(include_url=False):
        loc = _loc(e["loc"])
        field = ".".join(p for p in (prefix, loc) if p)
        msg = e["msg"].removeprefix("Value error, ")
        value = e.get("input")
        if value is not None and not isinstance(value, (dict, list)):
            text = repr(value)
            if len(text) <= 60:
                msg = f"{msg} (got {text})"
        items.append({"field": field, "message": msg})
    return items


def summary(items: list[dict[str, str]], what: str) -> str:
    """A one-line message for ``detail``: ``invalid X: field: message; ...`` (the first few problems)."""
    lines = [f"{i['field']}: {i['message']}" if i["field"] else i["message"] for i in items[:5]]
    more = f"; and {len(items) - 5} more" if len(items) > 5 else ""
    return f"invalid {what}: " + "; ".join(lines) + more
