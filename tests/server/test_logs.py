"""One log format for the service's lines and uvicorn's, on the streams uvicorn uses."""

import re
import subprocess
import sys

STAMP = r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3}"


def test_every_line_has_its_time_level_and_logger_and_the_access_log_goes_to_stdout() -> None:
    # A process of its own: the configuration is the whole process's logging.
    probe = (
        "import logging\n"
        "from server.logs import configure_logging\n"
        "configure_logging()\n"
        "logging.getLogger('ssts.jobs').info('in-process worker started')\n"
        "logging.getLogger('ssts.jobs').debug('not shown')\n"
        "logging.getLogger('uvicorn.error').info('Started server process')\n"
        "logging.getLogger('uvicorn.access').info('127.0.0.1:5 - \"GET /readyz HTTP/1.1\" 200')\n"
    )
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    lines = done.stderr.splitlines()
    assert all(re.fullmatch(STAMP + r" INFO (ssts\.jobs|uvicorn\.error): .*", line) for line in lines), lines
    assert [line.split(" ", 3)[3] for line in lines] == [
        "ssts.jobs: in-process worker started", "uvicorn.error: Started server process",
    ]
    assert re.fullmatch(STAMP + r' INFO uvicorn\.access: 127\.0\.0\.1:5 - "GET /readyz HTTP/1\.1" 200\n', done.stdout)
