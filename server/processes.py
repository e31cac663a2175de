"""`ssts serve --processes N`: N API processes on one port, supervised by the command's own process.

One API process serves requests on one core (its event loop and interpreter lock); a machine
with more cores answers more concurrent requests with more processes (docs/benchmarks.md).
uvicorn's supervisor spawns them from an import string, and each builds the app from the
environment (`create_app()`). What must happen once happens here, before any of them starts:
the migrations (N processes migrating at once would race over the schema) and the link-signing
key file. The in-process worker (`SSTS_WORKER_IN_PROCESS`) runs here too, beside the supervisor,
so the queue has one consumer however many API processes there are.
"""

from __future__ import annotations

import os

from .config import Settings
from .jobs.worker import InProcessWorker
from .logs import LOG_CONFIG
from .runtime import Runtime

# What every API process is told: the supervisor migrated and runs the jobs.
API_PROCESS_ENVIRONMENT = {"SSTS_WORKER_IN_PROCESS": "false", "SSTS_MIGRATE_ON_STARTUP": "false"}


def serve_processes(runtime: Runtime, host: str, port: int, processes: int) -> None:
    """Serve with `processes` API processes until SIGINT/SIGTERM. `runtime` is the supervisor's
    own, already migrated; it runs the in-process worker when the settings ask for one."""
    import uvicorn

    settings: Settings = runtime.settings
    if settings.url_signing_key is None:
        runtime.link_signer()  # the key file exists before the processes read it
    worker = InProcessWorker(runtime, settings.workers) if settings.worker_in_process else None
    os.environ.update(API_PROCESS_ENVIRONMENT)  # inherited by the spawned API processes
    if worker is not None:
        worker.start()
    try:
        uvicorn.run(
            "server.app:create_app", factory=True, host=host, port=port, workers=processes, log_config=LOG_CONFIG,
            # A process that is still importing on a loaded machine is not hung.
            timeout_worker_healthcheck=30,
        )
    finally:
        if worker is not None:
            worker.stop()
