"""The full `ssts` command: the engine's commands plus `token`, `db`, `serve` and `worker`.

The engine's Typer app (`ssts_engine.cli.app`) gets this module's groups added to it, so
`ssts calibrate ...` and `ssts token create ...` are one program, and errors print as
one `error: ...` line with exit status 2 (the engine's `main`). `token` and `db` talk to
the database directly (settings from `SSTS_*`), so the first token exists before the
server first runs.
"""

from __future__ import annotations

import os
from typing import Annotated, Any

import typer
from pydantic import ValidationError
from rich.console import Console
from rich.table import Table

from ssts_engine import SstsError
from ssts_engine.cli import app
from ssts_engine.cli import main as engine_main

from .auth import service as auth_service
from .config import Settings
from .db import migrate
from .db.engine import transaction
from .errors import ProblemError
from .runtime import Runtime

token_app = typer.Typer(no_args_is_help=True, help="Create, list and revoke API tokens (in the database directly).")
db_app = typer.Typer(no_args_is_help=True, help="The service's database.")
app.add_typer(token_app, name="token")
app.add_typer(db_app, name="db")

err = Console(stderr=True, highlight=False, soft_wrap=True)


class CliError(SstsError):
    """A command that cannot be carried out; the engine's `main` prints it as one line."""


def main() -> None:
    engine_main()


def _runtime() -> Runtime:
    runtime = Runtime.from_settings(_settings())
    try:
        runtime.migrate()
    except Exception as exc:
        runtime.close()
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CliError(f"cannot open the database {_safe_url(runtime.settings.database_url)}: {reason}") from exc
    return runtime


@token_app.command("create")
def token_create(
    org: Annotated[str, typer.Option("--org", help="Organisation the token acts for; created if new.")],
    name: Annotated[str, typer.Option("--name", help="A label to tell tokens apart.")] = "",
) -> None:
    """Make a token. It is shown once, alone on the last line: store it now."""
    if not org.strip():
        raise CliError("--org must not be empty")
    runtime = _runtime()
    try:
        with transaction(runtime.sessions) as session:
            made = auth_service.create_token(session, org, name)
            token_id, org_name = made.token.id, made.token.organisation.name
    except ValueError as exc:
        raise CliError(str(exc)) from exc
    finally:
        runtime.close()
    if made.organisation_created:
        err.print(f"created organisation {org_name!r}")
    err.print(f"token {token_id} for organisation {org_name!r}" + (f" ({name})" if name else "") + ":")
    print(made.secret)


@token_app.command("list")
def token_list(
    org: Annotated[str | None, typer.Option("--org", help="Only this organisation's tokens.")] = None,
) -> None:
    """List tokens (never their secrets)."""
    runtime = _runtime()
    try:
        with transaction(runtime.sessions) as session:
            tokens = auth_service.list_tokens(session, org)
            rows = [
                (
                    str(t.id),
                    t.organisation.name,
                    t.name,
                    t.prefix + "...",
                    f"{t.created_at:%Y-%m-%d %H:%M}",
                    f"{t.revoked_at:%Y-%m-%d %H:%M}" if t.revoked_at else "",
                )
                for t in tokens
            ]
    except ProblemError as exc:
        raise CliError(exc.detail) from exc
    finally:
        runtime.close()
    table = Table("id", "organisation", "name", "token", "created (UTC)", "revoked (UTC)")
    for row in rows:
        table.add_row(*row)
    Console().print(table)


@token_app.command("revoke")
def token_revoke(token_id: Annotated[int, typer.Argument(help="The token's id, from `ssts token list`.")]) -> None:
    """Revoke a token: requests with it get 401 from now on."""
    runtime = _runtime()
    try:
        with transaction(runtime.sessions) as session:
            token = auth_service.revoke_token(session, token_id)
            org_name = token.organisation.name
    except ProblemError as exc:
        raise CliError(exc.detail) from exc
    finally:
        runtime.close()
    err.print(f"revoked token {token_id} of organisation {org_name!r}")


@db_app.command("upgrade")
def db_upgrade() -> None:
    """Apply the database migrations (alembic upgrade head); the server also does this on start-up."""
    runtime = _runtime()
    try:
        revision = migrate.current_revision(runtime.engine)
    finally:
        runtime.close()
    err.print(f"database {_safe_url(runtime.settings.database_url)} is at revision {revision}")


@app.command("serve")
def serve(
    host: Annotated[str, typer.Option(help="Address to listen on.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Port to listen on.")] = 8000,
    workers: Annotated[
        int,
        typer.Option(
            "--workers", min=1, max=64,
            help="API processes under uvicorn's supervisor, about one a core. Not SSTS_WORKERS (jobs run at "
            "once): jobs still run once, in this command's own process, or in `ssts worker`.",
        ),
    ] = 1,
) -> None:
    """Run the API server with an in-process job worker (SSTS_WORKER_IN_PROCESS=false: the API alone)."""
    import uvicorn

    from .logs import LOG_CONFIG

    settings = _settings()
    # Behind a reverse proxy, X-Forwarded-Proto/-For from its address make the links https.
    options: dict[str, Any] = {
        "host": host, "port": port, "log_config": LOG_CONFIG, "proxy_headers": True,
        "forwarded_allow_ips": settings.forwarded_allow_ips,
    }
    if workers == 1:
        from .app import create_app

        uvicorn.run(create_app(settings), **options)
        return
    _serve_workers(workers, options)


# What each of several API processes is told: this command's own process migrated and runs the jobs.
API_PROCESS_ENVIRONMENT = {"SSTS_WORKER_IN_PROCESS": "false", "SSTS_MIGRATE_ON_STARTUP": "false"}


def _serve_workers(workers: int, options: dict[str, Any]) -> None:
    """`workers` API processes under uvicorn's supervisor, each building the app from the environment
    (`create_app()`). What must happen once happens here first: the migrations (processes migrating
    at once would race over the schema) and the link-signing key file; and the in-process worker
    runs here, beside the supervisor, so the queue has one consumer however many API processes serve."""
    import uvicorn

    from .logs import configure_logging

    configure_logging()  # this process's own lines: the worker's, before uvicorn's supervisor starts
    runtime = _runtime()
    try:
        if runtime.settings.url_signing_key is None:
            runtime.link_signer()  # the key file exists before the API processes read it
        worker = None
        if runtime.settings.worker_in_process:
            from .jobs.worker import InProcessWorker  # the engine (torch): the API processes need none of it

            worker = InProcessWorker(runtime, runtime.settings.workers)
        os.environ.update(API_PROCESS_ENVIRONMENT)  # inherited by the spawned API processes
        if worker is not None:
            worker.start()
        try:
            # timeout_worker_healthcheck: an API process still importing on a loaded machine is not hung.
            uvicorn.run("server.app:create_app", factory=True, workers=workers, timeout_worker_healthcheck=30,
                        **options)
        finally:
            if worker is not None:
                worker.stop()
    finally:
        runtime.close()


@app.command("worker")
def worker(
    workers: Annotated[
        int | None, typer.Option("--workers", min=1, help="Worker processes (default SSTS_WORKERS, 1).")
    ] = None,
) -> None:
    """Run job workers alone (one per GPU), on the queue of SSTS_QUEUE_URL; stop with Ctrl-C."""
    from .jobs.worker import run_workers
    from .logs import configure_logging

    configure_logging()
    settings = _settings()
    run_workers(settings, workers or settings.workers)


def _settings() -> Settings:
    try:
        return Settings()
    except ValidationError as exc:
        raise CliError(f"bad SSTS_* setting: {exc}") from exc


def _safe_url(url: str) -> str:
    """The URL without a password."""
    from sqlalchemy.engine import make_url

    try:
        return make_url(url).render_as_string(hide_password=True)
    except Exception:
        return url.split("@")[-1]
