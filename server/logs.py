"""One log format for every line the service prints: ours (`ssts.*`), uvicorn's and its access log.

uvicorn's own configuration prints no time, colours its lines for a terminal, and configures
no root handler, so the service's INFO lines (a job started, the in-process worker started)
went nowhere under `ssts serve`. Its access formatter also copies each record twice and looks
up the status phrase, about 60 us a line (docs/benchmarks.md).
`LOG_CONFIG` is handed to uvicorn (`log_config=`), which applies it in every API process;
`ssts worker` applies it itself.
"""

from __future__ import annotations

import logging.config
from typing import Any

LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"

LOG_CONFIG: dict[str, Any] = {
    "version": 1,
    "disable_existing_loggers": False,
    "formatters": {"plain": {"format": LOG_FORMAT}},
    "handlers": {
        # As uvicorn: the access log on stdout, everything else on stderr.
        "stderr": {"class": "logging.StreamHandler", "formatter": "plain", "stream": "ext://sys.stderr"},
        "stdout": {"class": "logging.StreamHandler", "formatter": "plain", "stream": "ext://sys.stdout"},
    },
    "loggers": {
        "uvicorn": {"level": "INFO"},  # uvicorn.error goes up to the root's handler
        "uvicorn.access": {"handlers": ["stdout"], "level": "INFO", "propagate": False},
    },
    "root": {"handlers": ["stderr"], "level": "INFO"},
}


def configure_logging() -> None:
    """`LOG_CONFIG` in this process, for the commands that run no uvicorn."""
    logging.config.dictConfig(LOG_CONFIG)
