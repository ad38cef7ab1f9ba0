"""``fluorosim keys create|list|revoke``: API keys of the service (stored as their SHA-256 in the service's
database, ``FLUOROSIM_DATABASE_URL``; the key is printed once, on stdout, when it is created)."""

from __future__ import annotations

from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from simulator.clitools import fail

from .keys import SCOPES, KeyError_, KeyStore
from .migrate import open_engine

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="API keys of the HTTP service (docs/service.md, Security).")


def _store(database_url: str | None) -> KeyStore:
    return KeyStore(open_engine(database_url))


DbOption = Annotated[str | None, typer.Option("--database-url", help="Default $FLUOROSIM_DATABASE_URL.")]


@app.command("create")
def create(
    name: Annotated[str, typer.Argument(help="A name for the key (who or what uses it); unique.")],
    scope: Annotated[str, typer.Option(help="read, submit or admin (each includes the ones before).")] = "submit",
    max_active_jobs: Annotated[int | None, typer.Option(min=1, help="Queued plus running jobs (default "
                                                        "$FLUOROSIM_KEY_MAX_ACTIVE_JOBS, 10).")] = None,
    photons_per_day: Annotated[float | None, typer.Option(min=1, help="Photons per 24 h (default "
                                                          "$FLUOROSIM_KEY_PHOTONS_PER_DAY, 1e10).")] = None,
    max_stored_bytes: Annotated[int | None, typer.Option(min=1, help="Bytes of stored requests and results "
                                                         "(default $FLUOROSIM_KEY_MAX_STORED_BYTES).")] = None,
    database_url: DbOption = None,
) -> None:
    """Create a key and print it (once: only its hash is stored)."""
    if scope not in SCOPES:
        fail(f"--scope must be one of {', '.join(SCOPES)} (got {scope!r})")
    if not name.strip() or len(name) > 100:
        fail("NAME must be 1 to 100 characters")
    try:
        row, key = _store(database_url).create(name, scope, max_active_jobs=max_active_jobs,
                                                photons_per_day=int(photons_per_day) if photons_per_day else None,
                                                max_stored_bytes=max_stored_bytes, by="(command line)")
    except KeyError_ as exc:
        fail(str(exc))
    typer.echo(key)
    Console(stderr=True).print(f"key '{row.name}' ({row.scope}) created; it is shown only now: keep it. Send it as "
                               "'Authorization: Bearer KEY'.", highlight=False)


@app.command("list")
def list_keys(database_url: DbOption = None) -> None:
    """List the keys (never the keys themselves)."""
    t = Table("name", "scope", "created", "revoked", "max active jobs", "photons/day", "max stored bytes")
    for k in _store(database_url).list():
        t.add_row(k.name, k.scope, k.created_at.strftime("%Y-%m-%d %H:%M"),
                  k.revoked_at.strftime("%Y-%m-%d %H:%M") if k.revoked_at else "",
                  *(("default" if v is None else f"{v:,}") for v in (k.max_active_jobs, k.photons_per_day,
                                                                       k.max_stored_bytes)))
    Console().print(t)


@app.command("revoke")
def revoke(name: Annotated[str, typer.Argument(help="The key's name.")], database_url: DbOption = None) -> None:
    """Revoke a key: its next request is refused (401)."""
    try:
        _store(database_url).revoke(name, by="(command line)")
    except KeyError_ as exc:
        fail(str(exc))
    typer.echo(f"key '{name}' revoked")
