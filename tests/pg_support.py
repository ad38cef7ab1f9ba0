"""A throw-away PostgreSQL server for the tests (the ``pg_url`` fixture): ``initdb`` on a temporary directory,
``pg_ctl start`` listening on a unix socket only. The PostgreSQL 15 binaries are part of the machine image and of
CI's, so a server that cannot be started FAILS the tests (with the captured output); it is never skipped. initdb
refuses to run as root, so as root the server runs as the system user ``postgres`` (``runuser -u postgres --``).

Used by tests/spectra_db/test_postgres.py and tests/service/test_service_postgres.py (``from pg_support import
pg_url``: a module-scoped fixture, one server per module).
"""

from __future__ import annotations

import contextlib
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
from pathlib import Path

import pytest

from spectra_db import engine as engine_mod

PG_BIN_DIRS = ("/usr/local/bin", *sorted(str(p) for p in Path("/usr/lib/postgresql").glob("*/bin")))
STEP_TIMEOUT_S = 45  # each subprocess; initdb + start together stay well under a minute
SERVER_USER = "postgres"
DB_USER = "fluorosim"


# ---------------------------------------------------------------------------------------------- the server
def _pg_binary(name: str) -> str:
    for folder in PG_BIN_DIRS:
        path = Path(folder) / name
        if path.is_file() and os.access(path, os.X_OK):
            return str(path)
    found = shutil.which(name)
    if found:
        return found
    pytest.fail(f"PostgreSQL binary '{name}' not found in {', '.join(PG_BIN_DIRS)} or on PATH; the PostgreSQL 15 "
                "server binaries are part of this machine image and of CI's", pytrace=False)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _as_server_user(argv: list[str]) -> list[str]:
    return ["runuser", "-u", SERVER_USER, "--", *argv] if os.geteuid() == 0 else argv


def _run(argv: list[str], cwd: Path, what: str, log: Path | None = None) -> subprocess.CompletedProcess:
    """Run a server command, bounded; a failure fails the test with everything it printed."""
    cmd = _as_server_user(argv)
    try:
        proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=STEP_TIMEOUT_S,
                              stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"{what} timed out after {STEP_TIMEOUT_S} s: {cmd}\nstdout:\n{exc.stdout}\nstderr:\n{exc.stderr}"
                    f"{_log_text(log)}", pytrace=False)
    except OSError as exc:
        pytest.fail(f"{what} could not be run: {cmd}: {exc}", pytrace=False)
    if proc.returncode != 0:
        pytest.fail(f"{what} failed (exit {proc.returncode}): {cmd}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
                    f"{_log_text(log)}", pytrace=False)
    return proc


def _log_text(log: Path | None) -> str:
    if log is None or not log.exists():
        return ""
    with contextlib.suppress(OSError):
        return f"\nserver log ({log}):\n{log.read_text(errors='replace')[-8000:]}"
    return ""


@pytest.fixture(scope="module")
def pg_url():
    """URL of a fresh PostgreSQL 15 cluster's ``postgres`` database, on a unix socket; stopped and removed after."""
    initdb, pg_ctl = _pg_binary("initdb"), _pg_binary("pg_ctl")
    as_root = os.geteuid() == 0
    if as_root:
        try:
            account = pwd.getpwnam(SERVER_USER)
        except KeyError:
            pytest.fail(f"running as root, but there is no system user '{SERVER_USER}' to run PostgreSQL as",
                        pytrace=False)
        if shutil.which("runuser") is None:
            pytest.fail("running as root, but 'runuser' is not available to run PostgreSQL as "
                        f"'{SERVER_USER}'", pytrace=False)
    # /tmp explicitly as root: $TMPDIR may be a folder the server user cannot enter
    base = Path(tempfile.mkdtemp(prefix="fluorosim-pg-", dir="/tmp" if as_root else None))
    sock = Path(tempfile.mkdtemp(prefix="pgsock-", dir="/tmp"))  # short: unix socket paths are limited to ~107 bytes
    data, log = base / "data", base / "server.log"
    started = False
    try:
        os.chmod(base, 0o700)
        os.chmod(sock, 0o777)
        if as_root:
            os.chown(base, account.pw_uid, account.pw_gid)
        port = _free_port()
        _run([initdb, "-D", str(data), "-A", "trust", "-U", DB_USER, "--no-sync", "-E", "UTF8", "--locale=C"],
             base, "initdb")
        options = f"-k {sock} -p {port} -c listen_addresses='' -c fsync=off"
        started = True  # from here on, always try to stop it
        _run([pg_ctl, "-D", str(data), "-l", str(log), "-o", options, "-w", "-t", str(STEP_TIMEOUT_S - 10), "start"],
             base, "pg_ctl start", log)
        yield f"postgresql+psycopg://{DB_USER}@/postgres?host={sock}&port={port}"
    finally:
        engine_mod.dispose_all()  # close pooled connections before the server goes away
        try:
            if started:
                with contextlib.suppress(subprocess.TimeoutExpired, OSError):
                    subprocess.run(_as_server_user([pg_ctl, "-D", str(data), "-m", "immediate", "-w", "stop"]),
                                   cwd=base, capture_output=True, timeout=STEP_TIMEOUT_S, stdin=subprocess.DEVNULL)
        finally:
            shutil.rmtree(base, ignore_errors=True)
            shutil.rmtree(sock, ignore_errors=True)
