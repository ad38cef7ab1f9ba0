"""Errors the service answers with, and their one JSON form (:func:`error_body`, the schema
:class:`service.schemas.ErrorPublic`): ``{"detail": str, "errors": [{"field", "message"}]}``.

Invalid input is 422 with one item per problem, naming the field by its dotted path and the limit it broke, as the
command line writes it: both flatten pydantic's errors with :func:`simulator.errors.flatten_validation_errors`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from pydantic import ValidationError

from simulator.errors import flatten_validation_errors

REQUEST_PARTS = ("body", "query", "path", "header", "cookie")
"""The first element of a FastAPI request-validation location: where in the request the field is."""


def error_body(detail: str, errors: list[dict[str, str]] | None = None) -> dict[str, Any]:
    """The JSON body of every error response."""
    return {"detail": detail, "errors": errors or []}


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
        """The JSON body (:func:`error_body`)."""
        return error_body(self.detail, self.errors)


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


def validation_items(exc: ValidationError, prefix: str = "") -> list[dict[str, str]]:
    """One ``{"field", "message"}`` per pydantic error: the dotted path (union tags dropped, ``prefix`` put in
    front), the message and the offending value when short (:func:`simulator.errors.flatten_validation_errors`)."""
    return [p.item() for p in flatten_validation_errors(exc, prefix)]


def request_validation_items(errors: Iterable[Mapping[str, Any]]) -> list[dict[str, str]]:
    """The items of FastAPI's ``RequestValidationError``: the location's request part (body, query, ...) left out
    of the field (a field at the body's root is ``body``), a body that is not JSON said so."""
    items = []
    for e in errors:
        loc = list(e.get("loc", ()))
        if loc and loc[0] in REQUEST_PARTS:
            where = loc.pop(0)
            if where == "body" and e.get("type") == "json_invalid":
                loc = []
        if e.get("type") == "json_invalid":
            ctx = e.get("ctx") or {}
            field = ".".join(str(p) for p in loc) or "body"
            msg = str(e.get("msg", "invalid")).removeprefix("Value error, ")
            items.append({"field": field, "message": f"not valid JSON: {ctx.get('error', msg)}"})
            continue
        # request models have no union tags: nothing is dropped from their paths
        (problem,) = flatten_validation_errors([{**e, "loc": tuple(loc)}], drop=())
        items.append({"field": problem.field or "body", "message": problem.message})
    return items


def summary(items: list[dict[str, str]], what: str) -> str:
    """A one-line message for ``detail``: ``invalid X: field: message; ...`` (the first few problems)."""
    lines = [f"{i['field']}: {i['message']}" if i["field"] else i["message"] for i in items[:5]]
    more = f"; and {len(items) - 5} more" if len(items) > 5 else ""
    return f"invalid {what}: " + "; ".join(lines) + more
