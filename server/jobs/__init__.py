"""Jobs: calibration, training and segmentation runs, queued and run by workers.

The table is the truth about a job (status, progress, heartbeat, attempts, error); the
queue only carries job ids. The routes, the Huey tasks and the workers come with the jobs
slice of issue 4; this slice fixes the schema.
"""
