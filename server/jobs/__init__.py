"""Jobs: calibration, training and segmentation runs, queued and run by workers.

The table is the truth about a job (status, progress, heartbeat, attempts, error); the
queue (Huey, `queue.py`) only carries job ids. `service.py` holds the rules of creating and
cancelling, `runner.py` what a worker does with an id (claim, heartbeat, finish, reap),
`tasks.py` what each kind does with the engine, `worker.py` the worker threads and processes.
"""
