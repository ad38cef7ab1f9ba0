"""``GET /health`` and ``GET /ready``."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from ..auth import PublicRead
from ..deps import StateDep
from ..schemas import HealthPublic, ReadyPublic
from ..version import __version__

router = APIRouter(tags=["health"])


@router.get("/health", response_model=HealthPublic)
def health(_caller: PublicRead) -> HealthPublic:
    """200 while the process runs."""
    return HealthPublic(status="ok", version=__version__)


@router.get("/ready", response_model=ReadyPublic,
            responses={503: {"model": ReadyPublic, "description": "Starting: the database is being migrated, the "
                                                                  "workers are warming up, or they cannot reach "
                                                                  "their Dask cluster yet (`problems`; "
                                                                  "`Retry-After`)."}})
def ready(state: StateDep, _caller: PublicRead) -> ReadyPublic | JSONResponse:
    """200 once the database is migrated and every worker has compiled (or loaded) the kernels; 503 before."""
    pool = state.pool
    body = ReadyPublic(
        status="ready" if state.ready else "starting", database=state.db_ready,
        kernels=bool(pool is not None and pool.started_ready), workers=state.settings.workers,
        workers_ready=pool.workers_ready if pool is not None else 0,
        warmup_s=sorted(pool.warm.values()) if pool is not None else [], recovered=state.recovered,
        problems=[f"worker {i}: {why}" for i, why in sorted(pool.problems.items())] if pool is not None else [])
    if state.ready:
        return body
    return JSONResponse(body.model_dump(mode="json"), status_code=503,
                        headers={"Retry-After": str(state.settings.retry_after_s)})
