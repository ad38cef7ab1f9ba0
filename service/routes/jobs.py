"""Jobs: ``POST /simulations``, ``POST /calibrations``, ``GET /jobs``, ``/jobs/{id}`` and its events, result,
plot and cancellation.

A submission is validated here (the scene, with dyes resolved, and the service's limits), stored as a queued job
(the database is the system of record) and picked up by a worker process. An identical input (the same
``scene_sha256``, which covers the seed and the photon count) on the same code version returns the finished job
(200, ``"cached": true``) or, while that job is still queued or running, that job (202).
"""

from __future__ import annotations

import asyncio
import functools
import json
import time
from collections.abc import AsyncIterator
from typing import Annotated, Any, Literal
from urllib.parse import urlencode

from fastapi import APIRouter, Query, Request, Response
from fastapi.responses import StreamingResponse

from simulator.api import package_version
from simulator.checks import CHECKS_VERSION

from ..deps import JsonBody, RepoDep, SettingsDep, StateDep, StoreDep
from ..errors import Busy, Conflict, NotFound, ServiceError
from ..jobs import Submission, calibration_unavailable, validate_calibration, validate_simulation
from ..plot import result_csv, result_png
from ..schemas import CalibrationCreate, ErrorPublic, JobKind, JobLinks, JobPage, JobPublic, JobResultPublic, JobStatus
from ..state import ServiceState
from ..store import JobNotFound, JobRow, JobStateError, JobStore

router = APIRouter(tags=["jobs"])

Responses = dict[int | str, dict[str, Any]]

E404: Responses = {404: {"model": ErrorPublic, "description": "No job with that id."}}
E422: Responses = {422: {"model": ErrorPublic, "description": "Invalid input: one item per problem, naming the field "
                                                            "and the limit."}}
E503: Responses = {503: {"model": ErrorPublic, "description": "Starting: the database is not migrated yet "
                                                            "(`Retry-After`)."}}
SUBMIT: Responses = {**E422, **E503,
          200: {"model": JobPublic, "description": "An identical input already succeeded: that job "
                                                   "(`\"cached\": true`)."},
          413: {"model": ErrorPublic, "description": "The body is over the size limit."},
          429: {"model": ErrorPublic, "description": "The queue is full (`Retry-After`)."}}
SCENE_BODY = {"requestBody": {"required": True, "description": "A scene (the JSON of `fluorosim simulate`).",
                              "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Scene"}}}}}


def public(row: JobRow, cached: bool = False) -> JobPublic:
    """The public form of a stored job."""
    base = f"/jobs/{row.id}"
    return JobPublic(id=row.id, kind=row.kind, status=row.status, progress=row.progress, stage=row.stage,
                     created_at=row.created_at, started_at=row.started_at, finished_at=row.finished_at,
                     error=row.error, cached=cached, cancel_requested=row.cancel_requested, attempts=row.attempts,
                     photons=row.photons,
                     links=JobLinks(self=base, events=f"{base}/events", result=f"{base}/result",
                                    plot=f"{base}/plot.png", cancel=f"{base}/cancel"))


def _row(store: JobStore, job_id: str) -> JobRow:
    try:
        return store.get(job_id)
    except JobNotFound as exc:
        raise NotFound(str(exc)) from None


@functools.cache
def code_version() -> str:
    """The installed fluorosim version and the checks' rules version (cached: reading package metadata costs
    milliseconds). Part of the cache key: a result checked by older rules (simulator.checks.CHECKS_VERSION) is
    not served as current."""
    return f"{package_version()}+checks{CHECKS_VERSION}"


def _submit(sub: Submission, state: ServiceState, store: JobStore, response: Response) -> JobPublic:
    version = code_version()
    same = store.find_same(sub.kind, sub.cache_key, version)
    if same is not None:
        response.headers["Location"] = f"/jobs/{same.id}"
        if same.status == "succeeded":
            response.status_code = 200
            return public(same, cached=True)
        response.status_code = 202
        return public(same)
    waiting = store.count_waiting()
    if waiting >= state.settings.max_queue:
        raise Busy(f"the queue is full: {waiting} jobs are waiting (at most {state.settings.max_queue}, "
                   "FLUOROSIM_MAX_QUEUE); try again later", headers={"Retry-After": str(state.settings.retry_after_s)})
    row = store.create(sub.kind, sub.request, cache_key=sub.cache_key, code_version=version, photons=sub.photons)
    if state.pool is not None:
        state.pool.notify()
    response.headers["Location"] = f"/jobs/{row.id}"
    response.status_code = 202
    return public(row)


@router.post("/simulations", status_code=202, response_model=JobPublic, responses=SUBMIT, openapi_extra=SCENE_BODY)
def submit_simulation(data: JsonBody, state: StateDep, store: StoreDep, repo: RepoDep, settings: SettingsDep,
                      response: Response):
    """Queue a simulation of a scene (202, ``Location: /jobs/{id}``). The scene is validated as
    ``fluorosim simulate`` validates it, plus this service's limits (photons, interactions per photon, result
    size)."""
    return _submit(validate_simulation(data, settings, repo), state, store, response)


@router.post("/calibrations", status_code=202, response_model=JobPublic,
             responses={**SUBMIT, 501: {"model": ErrorPublic, "description": "The calibration module is not "
                                                                             "installed on this service."}})
def submit_calibration(body: CalibrationCreate, state: StateDep, store: StoreDep, repo: RepoDep,
                       settings: SettingsDep, response: Response):
    """Queue a calibration of a scene against lab data (202, ``Location: /jobs/{id}``); 501 where the
    calibration module (``simulator.calibration``) is not installed."""
    why = calibration_unavailable()
    if why is not None:
        raise ServiceError(why, status_code=501)
    return _submit(validate_calibration(body.spec, body.data, settings, repo), state, store, response)


@router.get("/jobs", response_model=JobPage, responses={**E422, **E503})
def list_jobs(store: StoreDep, request: Request,
              status: Annotated[list[JobStatus] | None, Query(description="Repeat for several.")] = None,
              kind: JobKind | None = None,
              limit: Annotated[int, Query(ge=1, le=100)] = 20,
              offset: Annotated[int, Query(ge=0, le=10**9)] = 0):
    """Jobs, newest first, filtered by ``status`` (repeatable) and ``kind``; ``limit`` and ``offset`` page them
    (``next`` is the next page's URL)."""
    rows, total = store.list(status=list(dict.fromkeys(status)) if status else None, kind=kind, limit=limit,
                             offset=offset)
    nxt = None
    if offset + len(rows) < total:
        params = [(k, v) for k, v in request.query_params.multi_items() if k not in ("limit", "offset")]
        nxt = "/jobs?" + urlencode([*params, ("limit", str(limit)), ("offset", str(offset + limit))])
    return JobPage(items=[public(r) for r in rows], total=total, limit=limit, offset=offset, next=nxt)


@router.get("/jobs/{job_id}", response_model=JobPublic, responses={**E404, **E503})
def get_job(job_id: str, store: StoreDep):
    """A job's state and progress."""
    return public(_row(store, job_id))


def _sse(event: str, n: int, data: str) -> str:
    return f"id: {n}\nevent: {event}\ndata: {data}\n\n"


@router.get("/jobs/{job_id}/events", responses={
    **E404, **E503,
    200: {"content": {"text/event-stream": {"schema": {"type": "string"}}},
          "description": "Server-sent events: `progress` (data: the job, as `GET /jobs/{id}`) whenever its status, "
                         "progress or stage changes, then one `end` with the final job; the stream then closes."}})
async def job_events(job_id: str, store: StoreDep, state: StateDep):
    """Progress of a job as server-sent events, until it finishes."""
    first = await asyncio.to_thread(_row, store, job_id)
    poll = state.settings.poll_interval_s

    async def stream() -> AsyncIterator[str]:
        yield "retry: 2000\n\n"
        row, last, n, sent_at = first, None, 0, time.monotonic()
        while True:
            key = (row.status, round(row.progress, 4), row.stage, row.cancel_requested)
            if key != last:
                n += 1
                last = key
                data = public(row).model_dump_json()
                yield _sse("end" if row.finished else "progress", n, data)
                sent_at = time.monotonic()
            if row.finished or state.stopping:
                return
            if time.monotonic() - sent_at > 15:
                yield ": keep-alive\n\n"
                sent_at = time.monotonic()
            await asyncio.sleep(poll)
            try:
                row = await asyncio.to_thread(store.get, job_id)
            except JobNotFound:
                return

    return StreamingResponse(stream(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})


def _result(store: JobStore, job_id: str) -> tuple[JobRow, str]:
    row = _row(store, job_id)
    try:
        return row, store.result(job_id)
    except JobStateError as exc:
        raise Conflict(str(exc)) from None


@router.get("/jobs/{job_id}/result", response_model=JobResultPublic, responses={
    **E404, **E503, **E422,
    200: {"content": {"text/csv": {"schema": {"type": "string"}}},
          "description": "The result with its provenance (JSON), or with `format=csv` a simulation's detector "
                         "spectra: detector,wavelength_nm,photons_per_nm,photons_per_nm_stderr,"
                         "fluorescence_photons_per_nm,fluorescence_photons_per_nm_stderr."},
    409: {"model": ErrorPublic, "description": "The job has not succeeded (queued, running, failed, cancelled), or "
                                              "`format=csv` of a calibration."}})
def job_result(job_id: str, store: StoreDep, state: StateDep, format: Literal["json", "csv"] = "json"):
    """The result of a succeeded job (409 while it is unfinished, or when it failed or was cancelled)."""
    row, body = _result(store, job_id)
    if format == "csv":
        if row.kind != "simulation":
            raise Conflict(f"job '{job_id}' is a {row.kind}: only simulation results have detector spectra as CSV")
        key = ("csv", job_id)
        data = state.plot_cache.get(key)
        if data is None:
            data = result_csv(body)
            state.plot_cache.put(key, data)
        return Response(data, media_type="text/csv",
                        headers={"Content-Disposition": f'attachment; filename="job-{job_id}.csv"'})
    head = json.dumps({"job_id": row.id, "kind": row.kind})[:-1]
    return Response(f'{head}, "result": {body}}}'.encode(), media_type="application/json")


@router.get("/jobs/{job_id}/plot.png", response_class=Response, responses={
    **E404, **E503,
    200: {"content": {"image/png": {"schema": {"type": "string", "format": "binary"}}},
          "description": "The detector spectra with their standard errors."},
    409: {"model": ErrorPublic, "description": "The job has not succeeded, or it is a calibration."}})
def job_plot(job_id: str, store: StoreDep, state: StateDep):
    """A PNG of a simulation's detector spectra (409 while unfinished)."""
    key = ("png", job_id)
    data = state.plot_cache.get(key)
    if data is None:
        row, body = _result(store, job_id)
        if row.kind != "simulation":
            raise Conflict(f"job '{job_id}' is a {row.kind}: only simulations have a plot")
        data = result_png(job_id, body)
        state.plot_cache.put(key, data)
    return Response(data, media_type="image/png")


@router.post("/jobs/{job_id}/cancel", status_code=202, response_model=JobPublic, responses={
    **E404, **E503,
    200: {"model": JobPublic, "description": "The job was queued and is now cancelled, or was cancelled already."},
    409: {"model": ErrorPublic, "description": "The job already succeeded or failed."}})
def cancel_job(job_id: str, store: StoreDep, response: Response):
    """Cancel a job: a queued one at once (200), a running one at its next batch boundary, within about a second
    (202; follow ``/jobs/{id}`` or its events)."""
    try:
        row = store.cancel(job_id)
    except JobNotFound as exc:
        raise NotFound(str(exc)) from None
    except JobStateError as exc:
        raise Conflict(str(exc)) from None
    response.status_code = 200 if row.finished else 202
    return public(row)
