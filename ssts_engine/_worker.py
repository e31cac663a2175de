"""The child side of `_parallel.run_jobs`: `python -m ssts_engine._worker`."""

from __future__ import annotations

import importlib
import pickle
import sys
from typing import Any


def main() -> None:
    (module, name), share = pickle.loads(sys.stdin.buffer.read())
    function: Any = importlib.import_module(module)
    for part in name.split("."):
        function = getattr(function, part)
    try:
        answer: tuple[bool, Any] = (True, [function(job) for job in share])
    except Exception as exc:  # sent back to the parent, which raises it
        answer = (False, exc)
    sys.stdout.buffer.write(pickle.dumps(answer, protocol=pickle.HIGHEST_PROTOCOL))


if __name__ == "__main__":
    main()
