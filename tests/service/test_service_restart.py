"""A real service (``fluorosim serve``, uvicorn, one worker) killed with SIGKILL in the middle of a job and
started again on the same database loses nothing: the finished result is kept byte for byte, the job that was
running is re-queued and finishes (attempt 2) with the result its seed fixes, and the job that was queued runs.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import urllib.error
import urllib.request

import pytest
from service_support import LONG_SCENE, SMALL_SCENE, scene, wait_for

from simulator import simulate
from simulator.scene import Scene


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def call(base: str, method: str, path: str, body: dict | None = None) -> tuple[int, dict | bytes]:
    data = json.dumps(body).encode() if body is not None else None
    req = urllib.request.Request(base + path, data=data, method=method,
                                 headers={"content-type": "application/json"} if data else {})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            raw, status, ctype = r.read(), r.status, r.headers.get("content-type", "")
    except urllib.error.HTTPError as e:
        raw, status, ctype = e.read(), e.code, e.headers.get("content-type", "")
    except (urllib.error.URLError, ConnectionError, TimeoutError):
        return 0, {}
    return status, json.loads(raw) if ctype.startswith("application/json") else raw


class Server:
    """``fluorosim serve`` in a subprocess of its own process group."""

    def __init__(self, db_url: str, port: int, log):
        env = {**os.environ, "FLUOROSIM_DATABASE_URL": db_url, "FLUOROSIM_MAX_PHOTONS": "5000000",
               "FLUOROSIM_POLL_INTERVAL_S": "0.05", "NUMBA_NUM_THREADS": "1",
               "FLUOROSIM_WORKER_NICE": "0"}
        self.proc = subprocess.Popen([sys.executable, "-c", "from simulator.cli import app; app()", "serve",
                                      "--port", str(port), "--workers", "1", "--log-level", "warning"],
                                     env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        self.base = f"http://127.0.0.1:{port}"

    def wait_ready(self, timeout: float = 180) -> dict:
        def ready():
            if self.proc.poll() is not None:
                raise AssertionError(f"the service exited with {self.proc.returncode}")
            status, body = call(self.base, "GET", "/ready")
            return body if status == 200 else None

        return wait_for(ready, timeout, interval=0.2, what="/ready")

    def kill(self) -> None:
        """SIGKILL the service process only (its workers must die with it)."""
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)

    def group_alive(self) -> bool:
        try:
            os.killpg(self.proc.pid, 0)
            return True
        except ProcessLookupError:
            return False

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


@pytest.fixture()
def servers(tmp_path):
    started = []
    log = open(tmp_path / "service.log", "ab")

    def start():
        s = Server(f"sqlite:///{tmp_path / 'restart.db'}", port, log)
        started.append(s)
        return s

    port = free_port()
    yield start
    for s in started:
        s.stop()
    log.close()


def job_state(base: str, job_id: str) -> dict:
    return call(base, "GET", f"/jobs/{job_id}")[1]


def test_a_service_killed_mid_job_and_restarted_loses_nothing(servers):
    first = servers()
    first.wait_ready()
    base = first.base
    status, done = call(base, "POST", "/simulations", scene(SMALL_SCENE, seed=41))
    assert status == 202
    wait_for(lambda: job_state(base, done["id"])["status"] == "succeeded", 60, what="the first job")
    _, before = call(base, "GET", f"/jobs/{done['id']}/result")

    long = scene(LONG_SCENE, photons=120_000, seed=42)
    status, running = call(base, "POST", "/simulations", long)
    assert status == 202
    status, queued = call(base, "POST", "/simulations", scene(SMALL_SCENE, seed=43))
    assert status == 202
    wait_for(lambda: job_state(base, running["id"])["progress"] > 0, 60, what="the long job to make progress")
    first.kill()
    # the worker dies with the service (PR_SET_PDEATHSIG): nothing is left writing to the database
    wait_for(lambda: not first.group_alive(), 10, what="the worker to exit")

    second = servers()
    ready = second.wait_ready()
    assert ready["recovered"] == {"requeued": 1, "failed": 0, "cancelled": 0}
    base = second.base
    assert job_state(base, done["id"])["status"] == "succeeded"
    _, after = call(base, "GET", f"/jobs/{done['id']}/result")
    assert after == before
    for job in (running, queued):
        wait_for(lambda j=job: job_state(base, j["id"])["status"] == "succeeded", 120, what=f"job {job['id']}")
    again = job_state(base, running["id"])
    assert again["attempts"] == 2 and again["error"] is None
    assert job_state(base, queued["id"])["attempts"] == 1
    # the re-run gives the result the seed fixes: that of an uninterrupted run
    _, body = call(base, "GET", f"/jobs/{running['id']}/result")
    local = json.loads(simulate(Scene.model_validate(long), threads=1).model_dump_json())
    assert body["result"]["ledger"] == local["ledger"]
    assert body["result"]["detectors"] == local["detectors"]
    # and identical submissions after the restart are cache hits
    status, cached = call(base, "POST", "/simulations", long)
    assert status == 200 and cached["cached"] is True and cached["id"] == running["id"]
