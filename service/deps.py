"""Typed FastAPI dependencies: the shared state, the settings, the job store and the spectra repository.

They are ``async`` because they do no I/O: FastAPI runs a plain ``def`` dependency in its thread pool, which would
cost a thread hop per dependency and request.
"""

from __future__ import annotations

import json
from typing import Annotated, Any

from fastapi import Depends, Request

from simulator.jsonlimits import depth_problem
from spectra_db import SpectraRepository

from .errors import Busy, InputError
from .settings import Settings
from .state import ServiceState
from .store import JobStore


async def get_state(request: Request) -> ServiceState:
    """The service's shared state."""
    return request.app.state.service


StateDep = Annotated[ServiceState, Depends(get_state)]


async def get_settings(state: StateDep) -> Settings:
    """The settings the service runs with."""
    return state.settings


def _starting(state: ServiceState) -> Busy:
    why = f" ({state.db_error})" if state.db_error else ""
    return Busy(f"the service is starting: the database is not migrated yet{why}", status_code=503,
                headers={"Retry-After": str(state.settings.retry_after_s)})


async def get_store(state: StateDep) -> JobStore:
    """The job store; 503 while the database is being migrated."""
    if not state.db_ready or state.store is None:
        raise _starting(state)
    return state.store


async def get_repo(state: StateDep) -> SpectraRepository:
    """The spectra repository; 503 while the database is being migrated."""
    if not state.db_ready or state.repo is None:
        raise _starting(state)
    return state.repo


SettingsDep = Annotated[Settings, Depends(get_settings)]
StoreDep = Annotated[JobStore, Depends(get_store)]
RepoDep = Annotated[SpectraRepository, Depends(get_repo)]


async def json_body(request: Request) -> Any:
    """The request body parsed as JSON (strict: NaN and infinity are refused, nesting bounded by
    ``FLUOROSIM_MAX_NESTING_DEPTH``); 422 naming the position when it is not JSON."""
    data = await _parse(request)
    why = depth_problem(data, request.app.state.service.settings.max_nesting_depth)
    if why is not None:
        msg = f"{why} (FLUOROSIM_MAX_NESTING_DEPTH)"
        raise InputError(f"invalid request: body: {msg}", [{"field": "body", "message": msg}])
    return data


async def _parse(request: Request) -> Any:
    raw = await request.body()
    if not raw.strip():
        raise InputError("invalid request: the body is empty; send a JSON object",
                         [{"field": "body", "message": "empty; send a JSON object"}])

    def refuse(name: str):
        raise ValueError(f"{name} is not a number JSON allows")

    try:
        return json.loads(raw, parse_constant=refuse)
    except UnicodeDecodeError:
        raise InputError("invalid request: the body is not UTF-8 text",
                         [{"field": "body", "message": "not UTF-8 text"}]) from None
    except json.JSONDecodeError as exc:
        msg = f"not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}"
        raise InputError(f"invalid request: {msg}", [{"field": "body", "message": msg}]) from None
    except RecursionError:
        raise InputError("invalid request: the JSON is nested too deeply",
                         [{"field": "body", "message": "nested too deeply"}]) from None
    except ValueError as exc:
        raise InputError(f"invalid request: {exc}", [{"field": "body", "message": str(exc)}]) from None


JsonBody = Annotated[Any, Depends(json_body)]
