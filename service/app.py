"""The FastAPI application: :func:`create_app` wires settings, database, worker pool, routes and error handling.

Start-up happens in the background, so that ``/health`` answers at once: the database is migrated (and seeded),
jobs a previous process left running are recovered (:meth:`service.store.JobStore.recover`), and the worker
pool is started; ``/ready`` answers 200 once the database is migrated and every worker has warmed up its kernels.
Until the database is ready, endpoints that need it answer 503 with ``Retry-After``.
"""

from __future__ import annotations

import asyncio
import json
import logging
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse
from pydantic.json_schema import models_json_schema
from sqlalchemy.exc import OperationalError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from simulator.scene import Scene
from spectra_db import SpectraRepository

from .errors import ServiceError, error_body, request_validation_items, summary
from .migrate import open_engine
from .pool import WorkerPool
from .routes import dyes, health, jobs
from .settings import Settings
from .state import ServiceState
from .store import JobStore
from .version import __version__

log = logging.getLogger("fluorosim.service")

async def _start(state: ServiceState) -> None:
    s = state.settings
    delay = 0.5
    while True:
        try:
            engine = await asyncio.to_thread(open_engine, s.database_url)
            break
        except Exception as exc:  # unreachable or locked database: keep trying, /ready says why
            state.db_error = f"{type(exc).__name__}: {exc}"
            log.warning("database not ready (%s); retrying in %.1f s", state.db_error, delay)
            await asyncio.sleep(delay)
            delay = min(2 * delay, 10.0)
    store = JobStore(engine)
    state.engine = engine
    state.store = store
    state.repo = SpectraRepository(engine)
    state.recovered = await asyncio.to_thread(store.recover, s.max_attempts)
    if any(state.recovered.values()):
        log.info("jobs left running by the previous process: %s", state.recovered)
    state.db_error = None
    state.db_ready = True
    pool = WorkerPool(s, store)
    pool.start()
    state.pool = pool
    await pool.supervise()


@asynccontextmanager
async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
    state: ServiceState = app.state.service
    task = asyncio.create_task(_start(state))
    state.tasks.append(task)
    try:
        yield
    finally:
        state.stopping = True
        task.cancel()
        try:
            await task
        except (asyncio.CancelledError, Exception):
            pass
        if state.pool is not None:
            await asyncio.to_thread(state.pool.stop)


class BodyLimit:
    """ASGI middleware: a request body over ``max_bytes`` gets 413 before the application reads it."""

    def __init__(self, app: ASGIApp, max_bytes: int):
        self.app = app
        self.max_bytes = max_bytes

    async def _refuse(self, send: Send, size: str) -> None:
        msg = (f"the request body ({size}) is over this service's limit of {self.max_bytes:,} bytes "
               "(FLUOROSIM_MAX_BODY_BYTES)")
        body = json.dumps(error_body(msg, [{"field": "body", "message": msg}])).encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                                (b"connection", b"close")]})
        await send({"type": "http.response.body", "body": body})

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        length = None
        for k, v in scope["headers"]:
            if k == b"content-length":
                try:
                    length = int(v)
                except ValueError:
                    length = None
                break
        if length is not None:
            if length > self.max_bytes:
                return await self._refuse(send, f"{length:,} bytes")
            return await self.app(scope, receive, send)
        if scope["method"] in ("GET", "HEAD", "OPTIONS"):
            return await self.app(scope, receive, send)
        # no Content-Length (chunked): read up to the limit, then hand the body on
        chunks: list[bytes] = []
        total = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":
                return
            part = message.get("body", b"")
            total += len(part)
            if total > self.max_bytes:
                return await self._refuse(send, f"over {self.max_bytes:,} bytes, chunked")
            chunks.append(part)
            if not message.get("more_body", False):
                break
        replay = [{"type": "http.request", "body": b"".join(chunks), "more_body": False}]

        async def replayed() -> Message:
            return replay.pop() if replay else await receive()

        return await self.app(scope, replayed, send)


def _error(status: int, detail: str, errors: list[dict[str, str]] | None = None,
           headers: dict[str, str] | None = None) -> JSONResponse:
    return JSONResponse(error_body(detail, errors), status_code=status, headers=headers)


def _install_handlers(app: FastAPI) -> None:
    @app.exception_handler(ServiceError)
    async def _service_error(_request: Request, exc: ServiceError):
        return JSONResponse(exc.body(), status_code=exc.status_code, headers=exc.headers or None)

    @app.exception_handler(RequestValidationError)
    async def _validation_error(_request: Request, exc: RequestValidationError):
        items = request_validation_items(exc.errors())
        return _error(422, summary(items, "request"), items)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(_request: Request, exc: StarletteHTTPException):
        if exc.status_code == 400 and exc.detail == "There was an error parsing the body":
            # FastAPI's answer to a body that is not UTF-8 JSON: invalid input like any other (422)
            msg = "not valid JSON (or not UTF-8 text)"
            return _error(422, f"invalid request: body: {msg}", [{"field": "body", "message": msg}])
        return _error(exc.status_code, str(exc.detail), headers=getattr(exc, "headers", None))

    @app.exception_handler(OperationalError)
    async def _database_busy(request: Request, exc: OperationalError):
        log.warning("database error on %s %s: %s", request.method, request.url.path, exc)
        return _error(503, "the database is unavailable or busy; try again", headers={
            "Retry-After": str(request.app.state.service.settings.retry_after_s)})

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception):  # a bug: logged with its traceback
        log.exception("unexpected error on %s %s", request.method, request.url.path)
        return _error(500, f"internal error ({type(exc).__name__}); the service log has the details")


def _openapi(app: FastAPI) -> Callable[[], dict[str, Any]]:
    def build() -> dict[str, Any]:
        if app.openapi_schema:
            return app.openapi_schema
        schema = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
        _, defs = models_json_schema([(Scene, "validation")], ref_template="#/components/schemas/{model}")
        comps = schema.setdefault("components", {}).setdefault("schemas", {})
        for name, s in defs.get("$defs", {}).items():
            comps.setdefault(name, s)
        app.openapi_schema = schema
        return schema

    return build


def create_app(settings: Settings | None = None) -> FastAPI:
    """The service application.

    Parameters
    ----------
    settings : Settings, optional
        Default: read from the environment (``FLUOROSIM_*``).
    """
    settings = settings or Settings()
    app = FastAPI(title="fluorosim", version=__version__, lifespan=_lifespan,
                  description="Spectra of the fluorosim database, and simulation and calibration jobs "
                              "(docs/service.md).")
    app.state.service = ServiceState(settings)
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes)
    _install_handlers(app)
    app.include_router(health.router)
    app.include_router(dyes.router)
    app.include_router(jobs.router)
    app.openapi = _openapi(app)  # type: ignore[method-assign]  # FastAPI's documented way to extend the schema
    return app
