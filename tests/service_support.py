"""Helpers of the service tests: test settings, a started test client, waiting for jobs, small scenes."""

from __future__ import annotations

import copy
import time
from contextlib import contextmanager
from pathlib import Path

from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings

MAX_PHOTONS = 5_000_000
"""Photon cap of the test settings (the service's default is 1e8)."""

SMALL_SCENE = {
    "geometry": {"kind": "slab", "thickness_cm": 0.1, "n_medium": 1.4},
    "medium": {"scattering_per_cm": 20.0, "absorption_per_cm": 2.0, "anisotropy": 0.8},
    "source": {"kind": "pencil", "wavelength_nm": 500.0},
    "detectors": [{"name": "below", "face": "bottom"}, {"name": "above", "face": "top"}],
    "spectral_grid": {"start_nm": 490, "stop_nm": 510, "step_nm": 5},
    "photons": 20_000, "seed": 1,
}
"""A scene that runs in well under a second."""

LONG_SCENE = {
    "geometry": {"kind": "slab", "thickness_cm": 1.0, "n_medium": 1.33},
    "medium": {"scattering_per_cm": 100.0, "absorption_per_cm": 0.01, "anisotropy": 0.9},
    "source": {"kind": "pencil", "wavelength_nm": 500.0},
    "detectors": [{"name": "below", "face": "bottom"}],
    "spectral_grid": {"start_nm": 500, "stop_nm": 500, "step_nm": 1},
    "photons": 4_000_000, "seed": 1,
}
"""About 370 interactions per photon: 4e6 photons take about a minute on one core (tests cancel it)."""


def scene(base: dict, **updates) -> dict:
    """A copy of ``base`` with top-level keys replaced."""
    out = copy.deepcopy(base)
    out.update(updates)
    return out


def make_settings(tmp: Path, **overrides) -> Settings:
    """Settings for tests: a database of their own, small limits, no workers unless asked."""
    values = dict(database_url=f"sqlite:///{tmp / 'service.db'}", workers=0, warmup=False, max_photons=MAX_PHOTONS,
                  max_calibration_photons=10**8, max_queue=1000, max_body_bytes=200_000,
                  poll_interval_s=0.05, cancel_grace_s=10.0)
    values.update(overrides)
    return Settings(**values)


def wait_for(predicate, timeout: float, interval: float = 0.05, what: str = "condition"):
    """Poll ``predicate()`` until it returns something truthy; returns it, or fails after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(interval)


@contextmanager
def started(settings: Settings, timeout: float = 120.0):
    """A test client whose service is ready (database migrated, workers warm)."""
    with TestClient(create_app(settings)) as client:
        wait_for(lambda: client.get("/ready").status_code == 200, timeout, what="/ready")
        yield client


def wait_job(client, job_id: str, timeout: float = 60.0, statuses=("succeeded", "failed", "cancelled")) -> dict:
    """Poll ``GET /jobs/{id}`` until the job's status is one of ``statuses``."""
    def done():
        j = client.get(f"/jobs/{job_id}").json()
        return j if j["status"] in statuses else None

    return wait_for(done, timeout, what=f"job {job_id} to reach {statuses}")
