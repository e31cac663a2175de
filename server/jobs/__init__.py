"""Jobs: calibration, training and segmentation runs, queued and run by workers.

The table is the truth about a job (status, progress, heartbeat, attempts, error); the
queue (Huey, `queue.py`) only carries job ids. `service.py` holds the rules of creating and
cancelling, `kinds/` each kind (its params, its checks, its phases with the engine), `phases.py`
what every phase shares (its inputs, its files, the save of its result), `runner.py` what a
worker does with an id (claim, heartbeat, finish, reap), `worker.py` the worker threads and
processes.
"""
