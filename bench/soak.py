"""A soak of the service in deployment mode under faults, over HTTP on loopback.

PostgreSQL (a fresh database on 127.0.0.1:5432, dropped afterwards), Redis (127.0.0.1:6379, a
queue name of this run's own), `ssts serve` with SSTS_WORKER_IN_PROCESS=false and two
`ssts worker` processes. A generated surgery (`ssts_engine.synth`) is segmented first (the
export surgery); then, while

- `--clients` clients each export the export surgery's masks (GET .../masks) and poll the soak
  job's status (GET /v1/jobs/{id}), in turn, `--think-s` apart,
- `--uploads` uploaders each trickle a video at `--trickle-bps` bytes/s, a new upload as soon as
  one ends (each to a surgery of its own organisation, with its own token: several users' slow
  uploads),
- a pipeline job runs on a second surgery, with `--extra-jobs` segment jobs queued behind it,
- the worker running the pipeline job is SIGKILLed once it is in its train phase, and a new
  worker started in its place,

latencies are recorded and compared with the same clients on an idle service. Printed: p50/p99
of status polls and exports, idle and during the soak (with errors and timeouts), jobs lost
(not succeeded: target 0), jobs run twice or with duplicate results (target 0), each server
process's resident memory before and after the soak, and what the trickling uploads got.
Job states are read from the database, not the API, so the run goes on if the API starves.

    .venv/bin/python bench/soak.py                       # the short run: 5-7 minutes on 2 cores
    .venv/bin/python bench/soak.py --frames 300 --epochs 20 --soak-s 1800 --clients 50
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import functools
import json
import os
import platform
import re
import secrets
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import uvloop
from sqlalchemy import Engine, create_engine, func, select, text
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.service import BIN, _KeptAliveGet, free_port, machine_speed, rss_kib, summary, wait_until_up
from server.auth.service import create_token
from server.calibrations.models import Calibration
from server.jobs.models import Job
from server.segmentations.models import Segmentation
from server.trained_models.models import TrainedModel
from ssts_engine.synth import SyntheticSurgeryFiles, generate, preset, write_synthetic_surgery

POSTGRES_ADMIN_URL = os.environ.get("SSTS_SOAK_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test")
REDIS_URL = os.environ.get("SSTS_SOAK_REDIS_URL", "redis://127.0.0.1:6379/0")
FINISHED = ("succeeded", "failed", "cancelled")
EXPORT_FORMAT = "coco"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=30, help="frames of each generated surgery")
    p.add_argument("--clients", type=int, default=50)
    p.add_argument("--think-s", type=float, default=0.5, help="each client's pause between requests")
    p.add_argument("--uploads", type=int, default=8, help="trickling uploads")
    p.add_argument("--trickle-bps", type=int, default=300, help="bytes a second of each trickling upload")
    p.add_argument("--idle-s", type=float, default=20.0, help="the idle baseline's length")
    p.add_argument("--soak-s", type=float, default=60.0, help="the soak lasts at least this long, and until "
                   "every job has finished")
    p.add_argument("--epochs", type=int, default=4, help="training epochs of the soak's pipeline job")
    p.add_argument("--iterations", type=int, default=5, help="calibration search iterations of the pipeline job")
    p.add_argument("--extra-jobs", type=int, default=3, help="segment jobs queued behind the pipeline job")
    p.add_argument("--lease-s", type=float, default=10.0, help="SSTS_JOB_LEASE_S: how soon a dead worker's job "
                   "runs again")
    p.add_argument("--request-timeout-s", type=float, default=30.0, help="a request unanswered this long counts "
                   "as a timeout")
    p.add_argument("--job-timeout-s", type=float, default=900.0, help="a job unfinished this long after the "
                   "soak began is lost")
    args = p.parse_args()
    print(f"machine: {platform.node()}, {os.cpu_count()} cores ({cpu_model()}), Python "
          f"{platform.python_version()}; {machine_speed()}; load average {load_average()}", flush=True)
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp, postgres_database() as database_url:
        folder = Path(tmp)
        files = write_synthetic_surgery(generate(preset("phantom", seed=0, frame_count=args.frames)),
                                        folder / "surgery")
        with Deployment(folder, database_url, args.lease_s) as deployment:
            Soak(deployment, files, args).run()
    print(f"soak: the whole run took {time.perf_counter() - started:.0f} s", flush=True)


def load_average() -> str:
    """The 1-minute load average: what else ran on these cores (the figures are only as quiet as they were)."""
    return f"{os.getloadavg()[0]:.1f}"


def cpu_model() -> str:
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown CPU"


@contextlib.contextmanager
def postgres_database() -> Iterator[str]:
    """The URL of a new empty PostgreSQL database, dropped afterwards."""
    admin = create_engine(POSTGRES_ADMIN_URL, isolation_level="AUTOCOMMIT", connect_args={"connect_timeout": 5})
    name = f"ssts_soak_{os.getpid()}_{secrets.token_hex(4)}"
    with admin.connect() as connection:
        connection.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        yield make_url(POSTGRES_ADMIN_URL).set(database=name).render_as_string(hide_password=False)
    finally:
        with admin.connect() as connection:
            connection.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


class Deployment:
    """`ssts serve` (the API alone) and two `ssts worker`, on PostgreSQL and Redis, each with its log."""

    def __init__(self, folder: Path, database_url: str, lease_s: float) -> None:
        self.folder = folder
        self.queue_name = f"ssts-soak-{secrets.token_hex(4)}"
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("SSTS_")} | {
            "SSTS_DATA_DIR": str(folder / "data"),
            "SSTS_STORAGE_DIR": str(folder / "storage"),
            "SSTS_DATABASE_URL": database_url,
            "SSTS_QUEUE_URL": REDIS_URL,
            "SSTS_QUEUE_NAME": self.queue_name,
            "SSTS_WORKER_IN_PROCESS": "false",
            "SSTS_JOB_LEASE_S": str(lease_s),
            "SSTS_JOB_HEARTBEAT_S": str(max(0.5, lease_s / 5)),
            "SSTS_DEVICE": "cpu",
            "SSTS_CALIBRATION_WORKERS": "1",
        }
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.db: Engine = create_engine(database_url.replace("postgresql://", "postgresql+psycopg://", 1))
        self.server: subprocess.Popen[bytes] | None = None
        self.workers: list[subprocess.Popen[bytes]] = []
        self.logs: list[Path] = []
        self.token = ""

    def __enter__(self) -> Deployment:
        self.token = subprocess.run(
            [BIN / "ssts", "token", "create", "--org", "soak"], env=self.env, check=True, capture_output=True,
            text=True,
        ).stdout.strip().splitlines()[-1]
        self.server = self._spawn(["serve", "--port", str(self.port)], "server.log")
        wait_until_up(f"{self.base}/healthz", self.server, f"the server did not start; see {self.logs[0]}")
        for _ in range(2):
            self.start_worker()
        return self

    def _spawn(self, args: list[str], log_name: str) -> subprocess.Popen[bytes]:
        log = self.folder / log_name
        self.logs.append(log)
        with log.open("ab") as out:
            return subprocess.Popen([BIN / "ssts", *args], env=self.env, stdout=out, stderr=subprocess.STDOUT,
                                    start_new_session=True)

    def new_token(self, organisation: str) -> str:
        """A token of `organisation` (made if new), written to the database directly."""
        with Session(self.db) as session:
            secret = create_token(session, organisation).secret
            session.commit()
        return secret

    def start_worker(self) -> subprocess.Popen[bytes]:
        worker = self._spawn(["worker"], f"worker-{len(self.workers) + 1}.log")
        self.workers.append(worker)
        return worker

    def live_workers(self) -> list[subprocess.Popen[bytes]]:
        return [w for w in self.workers if w.poll() is None]

    def job(self, job_id: str) -> dict[str, Any]:
        with self.db.connect() as connection:
            row = connection.execute(
                select(Job.status, Job.phase, Job.progress, Job.attempts, Job.worker_id).where(
                    Job.id == uuid.UUID(job_id))
            ).mappings().one()
        return dict(row)

    def result_rows(self) -> dict[str, dict[str, int]]:
        """Result rows per job id, for each result table (a job's re-run must replace, never add)."""
        counts: dict[str, dict[str, int]] = {}
        with self.db.connect() as connection:
            for model in (Calibration, TrainedModel, Segmentation):
                rows = connection.execute(
                    select(model.job_id, func.count()).where(model.job_id.is_not(None)).group_by(model.job_id))
                for job_id, n in rows:
                    counts.setdefault(str(job_id), {})[model.__tablename__] = int(n)
        return counts

    def staging_entries(self) -> list[str]:
        staging = self.folder / "storage" / ".staging"
        return sorted(p.name for p in staging.iterdir()) if staging.is_dir() else []

    def __exit__(self, *exc: object) -> None:
        for process in [*self.workers, *([self.server] if self.server else [])]:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGTERM)
        for process in [*self.workers, *([self.server] if self.server else [])]:
            try:
                process.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait(30)
        self.db.dispose()
        with contextlib.suppress(Exception):
            from huey import RedisHuey

            RedisHuey(self.queue_name, url=REDIS_URL).storage.flush_all()


@dataclass
class Latencies:
    """Each request's time by phase and kind, and what did not answer 200 in time."""

    times: dict[tuple[str, str], list[float]] = field(default_factory=dict)
    errors: dict[tuple[str, str], dict[str, int]] = field(default_factory=dict)

    def add(self, phase: str, kind: str, seconds: float) -> None:
        self.times.setdefault((phase, kind), []).append(seconds)

    def fail(self, phase: str, kind: str, reason: str) -> None:
        counts = self.errors.setdefault((phase, kind), {})
        counts[reason] = counts.get(reason, 0) + 1

    def line(self, phase: str, kind: str) -> str:
        values = self.times.get((phase, kind), [])
        errors = self.errors.get((phase, kind), {})
        told = summary(values) if values else "n=0"
        failed = ", ".join(f"{n} {reason}" for reason, n in sorted(errors.items())) or "none"
        return f"{kind} {phase}: {told}; not answered 200: {failed}"


@dataclass
class Trickle:
    """What one trickling upload sent and got."""

    sent: int = 0
    answer: str = "none (still sending at the end)"
    seconds: float = 0.0


class Soak:
    def __init__(self, deployment: Deployment, files: SyntheticSurgeryFiles, args: argparse.Namespace) -> None:
        self.d = deployment
        self.files = files
        self.args = args
        self.http = httpx.Client(base_url=deployment.base, headers={"Authorization": f"Bearer {deployment.token}"},
                                 timeout=600)
        self.latencies = Latencies()
        self.phase = "idle"
        self.stop = asyncio.Event()
        self.kill: dict[str, Any] = {}

    def run(self) -> None:
        description = json.loads(self.files.surgery.read_text())
        setup_started = time.perf_counter()
        export_surgery = self.uploaded_surgery(description)
        setup_job = self.post_job(export_surgery, "pipeline", {
            "calibrate": {"frames": "0-9", "iterations": 1, "refine": False}, "train": {"epochs": 1}})
        done = self.wait_job(setup_job, 900)
        if done["status"] != "succeeded":
            raise SystemExit(f"the export surgery's pipeline {done['status']}; see {self.d.folder}")
        self.http.get(f"/v1/surgeries/{export_surgery}/masks", params={"format": EXPORT_FORMAT}).raise_for_status()
        soak_surgery = self.uploaded_surgery(description)
        # Each trickling upload is another organisation's (its own token), as slow uploads of several users.
        trickle_surgeries = []
        for i in range(self.args.uploads):
            token = self.d.new_token(f"soak-upload-{i}")
            trickle_surgeries.append((token, self.created_surgery(description, token)))
        print(f"setup: export surgery segmented ({self.args.frames} frames) in "
              f"{time.perf_counter() - setup_started:.0f} s", flush=True)
        uvloop.run(self.measure(export_surgery, soak_surgery, setup_job, trickle_surgeries))

    def uploaded_surgery(self, description: dict[str, Any]) -> str:
        surgery_id = self.created_surgery(description)
        for kind, path in (("video", self.files.video), ("joints", self.files.joints)):
            self.http.put(f"/v1/surgeries/{surgery_id}/{kind}", content=path.read_bytes()).raise_for_status()
        return surgery_id

    def created_surgery(self, description: dict[str, Any], token: str | None = None) -> str:
        headers = {"Authorization": f"Bearer {token}"} if token else None
        return str(self.http.post("/v1/surgeries", json=description, headers=headers).raise_for_status().json()["id"])

    def post_job(self, surgery_id: str, kind: str, params: dict[str, Any]) -> str:
        response = self.http.post(f"/v1/surgeries/{surgery_id}/jobs", json={"kind": kind, "params": params})
        return str(response.raise_for_status().json()["id"])

    def wait_job(self, job_id: str, timeout_s: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        while True:
            job = self.d.job(job_id)
            if job["status"] in FINISHED or time.monotonic() > deadline:
                return job
            time.sleep(0.5)

    async def measure(
        self, export_surgery: str, soak_surgery: str, idle_job: str, trickles: list[tuple[str, str]]
    ) -> None:
        export = self.request(f"/v1/surgeries/{export_surgery}/masks?format={EXPORT_FORMAT}")
        idle = asyncio.create_task(self.clients(export, self.request(f"/v1/jobs/{idle_job}")))
        await asyncio.sleep(self.args.idle_s)
        self.stop.set()
        await idle
        await asyncio.sleep(2.0)  # the last answers settle before memory is read
        before = self.memory()
        self.stop = asyncio.Event()
        self.phase = "soak"
        pipeline = self.post_job(soak_surgery, "pipeline", {
            "calibrate": {"frames": "0-9", "iterations": self.args.iterations, "refine": False},
            "train": {"epochs": self.args.epochs}})
        extra = [self.post_job(export_surgery, "segment", {"frames": f"0-{min(9, self.args.frames - 1)}"})
                 for _ in range(self.args.extra_jobs)]
        jobs = [pipeline, *extra]
        soak_started = time.perf_counter()
        uploads: list[Trickle] = []
        tasks = [
            asyncio.create_task(self.clients(export, self.request(f"/v1/jobs/{pipeline}"))),
            *(asyncio.create_task(self.trickler(token, surgery_id, uploads)) for token, surgery_id in trickles),
            asyncio.create_task(self.kill_worker_mid_job(pipeline)),
        ]
        finished = await self.until_finished(jobs, soak_started)
        soak_s = time.perf_counter() - soak_started
        self.stop.set()
        await asyncio.gather(*tasks)
        await asyncio.sleep(2.0)
        after = self.memory()
        self.report(jobs, finished, soak_s, before, after, uploads)

    def request(self, path: str) -> bytes:
        return (f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{self.d.port}\r\nAuthorization: Bearer {self.d.token}\r\n"
                "Accept-Encoding: identity\r\n\r\n").encode()

    async def clients(self, export: bytes, status: bytes) -> None:
        buffer = bytearray(1 << 20)
        await asyncio.gather(*(self.client(i, export, status, buffer) for i in range(self.args.clients)))

    async def client(self, index: int, export: bytes, status: bytes, buffer: bytearray) -> None:
        """One client: an export, its pause, a status poll, its pause, ... on two kept-alive connections."""
        await asyncio.sleep(self.args.think_s * index / self.args.clients)  # spread the clients' starts
        connections: dict[str, _KeptAliveGet | None] = {"export": None, "status": None}
        requests = {"export": export, "status": status}
        warm = {"export": False, "status": False}
        loop = asyncio.get_running_loop()
        while not self.stop.is_set():
            for kind in ("export", "status"):
                phase = self.phase
                started = time.perf_counter()
                try:
                    connection = connections[kind]
                    if connection is None:
                        _, connection = await loop.create_connection(
                            functools.partial(_KeptAliveGet, requests[kind], buffer), "127.0.0.1", self.d.port)
                        connections[kind] = connection
                    await asyncio.wait_for(connection.get(), self.args.request_timeout_s)
                    if warm[kind]:  # a connection's first answer (its set-up, a cold cache) is not timed
                        self.latencies.add(phase, kind, time.perf_counter() - started)
                    warm[kind] = True
                except (TimeoutError, SystemExit, OSError) as exc:
                    self.latencies.fail(phase, kind, _reason(exc))
                    stale = connections[kind]
                    if stale is not None and stale.transport is not None:
                        stale.transport.close()
                    connections[kind] = None
                if self.stop.is_set():
                    break
                await asyncio.sleep(self.args.think_s)
        for connection in connections.values():
            if connection is not None and connection.transport is not None:
                connection.transport.close()

    async def trickler(self, token: str, surgery_id: str, uploads: list[Trickle]) -> None:
        """One slow uploader for the whole soak: a new upload as soon as the one before has ended."""
        while not self.stop.is_set():
            result = Trickle()
            uploads.append(result)
            await self.trickle(token, surgery_id, result)

    async def trickle(self, token: str, surgery_id: str, result: Trickle) -> None:
        """PUT the video at `--trickle-bps` bytes a second until it is sent, answered, or the soak ends."""
        body = self.files.video.read_bytes()
        started = time.perf_counter()
        try:
            reader, writer = await asyncio.open_connection("127.0.0.1", self.d.port)
        except OSError as exc:
            result.answer = f"cannot connect ({exc})"
            await asyncio.sleep(1.0)
            return
        head = (f"PUT /v1/surgeries/{surgery_id}/video HTTP/1.1\r\nHost: 127.0.0.1:{self.d.port}\r\n"
                f"Authorization: Bearer {token}\r\nContent-Type: video/mp4\r\n"
                f"Content-Length: {len(body)}\r\n\r\n").encode()
        step_s = 0.1
        piece = max(1, int(self.args.trickle_bps * step_s))
        answer = asyncio.create_task(reader.read(4096))
        try:
            writer.write(head)
            while result.sent < len(body) and not self.stop.is_set() and not answer.done():
                writer.write(body[result.sent:result.sent + piece])
                await writer.drain()
                result.sent = min(len(body), result.sent + piece)
                await asyncio.sleep(step_s)
            if result.sent >= len(body) and not answer.done():
                await asyncio.wait([answer], timeout=self.args.request_timeout_s)
            if answer.done():
                first = answer.result().split(b"\r\n", 1)[0].decode("latin-1", "replace")
                result.answer = first or "the server closed the connection without an answer"
        except OSError as exc:
            result.answer = f"connection failed ({exc.__class__.__name__})"
        finally:
            result.seconds = time.perf_counter() - started
            answer.cancel()
            writer.close()
            with contextlib.suppress(OSError):
                await writer.wait_closed()

    async def kill_worker_mid_job(self, job_id: str) -> None:
        """SIGKILL the worker running `job_id` once it trains, then start a new worker in its place."""
        while not self.stop.is_set():
            job = await asyncio.to_thread(self.d.job, job_id)
            if job["status"] == "running" and job["phase"] == "train" and job["worker_id"]:
                pid = int(job["worker_id"].split(":")[1])
                victim = next((w for w in self.d.live_workers() if w.pid == pid), None)
                if victim is None:
                    raise SystemExit(f"job {job_id} runs on pid {pid}, which is not one of this run's workers")
                os.killpg(victim.pid, signal.SIGKILL)
                killed_at = time.perf_counter()
                self.kill = {"pid": pid, "progress": job["progress"], "attempt": job["attempts"]}
                self.d.start_worker()
                while not self.stop.is_set():  # until another worker has taken the job again
                    job = await asyncio.to_thread(self.d.job, job_id)
                    if job["status"] in FINISHED or (job["status"] == "running" and job["attempts"] >
                                                     self.kill["attempt"]):
                        self.kill["resumed_after_s"] = time.perf_counter() - killed_at
                        return
                    await asyncio.sleep(0.2)
                return
            if job["status"] in FINISHED:
                return
            await asyncio.sleep(0.2)

    async def until_finished(self, jobs: list[str], started: float) -> dict[str, dict[str, Any]]:
        while True:
            states = {job_id: await asyncio.to_thread(self.d.job, job_id) for job_id in jobs}
            elapsed = time.perf_counter() - started
            if all(s["status"] in FINISHED for s in states.values()) and elapsed >= self.args.soak_s:
                return states
            if elapsed > self.args.job_timeout_s:
                return states
            await asyncio.sleep(1.0)

    def memory(self) -> dict[str, int]:
        """Resident memory (KiB) of the API process and of each live worker (its whole process tree)."""
        assert self.d.server is not None
        out = {f"server (pid {self.d.server.pid})": rss_kib(self.d.server.pid)}
        for worker in self.d.live_workers():
            out[f"worker (pid {worker.pid})"] = rss_kib(worker.pid)
        return out

    def report(self, jobs: list[str], states: dict[str, dict[str, Any]], soak_s: float, before: dict[str, int],
               after: dict[str, int], uploads: list[Trickle]) -> None:
        args = self.args
        print(f"soak: {soak_s:.0f} s; {args.clients} clients (export {EXPORT_FORMAT} of {args.frames} frames, then "
              f"a status poll, {args.think_s:g} s apart), {args.uploads} uploads at {args.trickle_bps} B/s, a "
              f"pipeline job ({args.iterations} search iterations, {args.epochs} epochs) and {args.extra_jobs} "
              f"segment jobs, one worker SIGKILLed mid-job; load average {load_average()} at its end", flush=True)
        for kind in ("status", "export"):
            for phase in ("idle", "soak"):
                print(self.latencies.line(phase, kind), flush=True)
        lost = [j for j in jobs if states[j]["status"] != "succeeded"]
        why = ", ".join(f"{j}: {states[j]['status']}" for j in lost)
        print(f"jobs: {len(jobs)} submitted, {len(jobs) - len(lost)} succeeded, lost {len(lost)}"
              + (f" ({why})" if lost else ""), flush=True)
        if self.kill:
            resumed = self.kill.get("resumed_after_s")
            print(f"kill: worker pid {self.kill['pid']} SIGKILLed at progress {self.kill['progress']:.2f} of the "
                  f"pipeline job (attempt {self.kill['attempt']}); another worker took it again after "
                  + (f"{resumed:.1f} s" if resumed is not None else "never"), flush=True)
        else:
            print("kill: the pipeline job never ran its train phase: no worker was killed", flush=True)
        runs = self.runs_started()
        results = self.d.result_rows()
        twice = [j for j in jobs if self.finished_runs(j) > 1]
        duplicated = [j for j in jobs if any(n > 1 for n in results.get(j, {}).values())]
        attempts = {j: states[j]["attempts"] for j in jobs}
        print(f"jobs run twice (more than one run finished): {len(twice)}; with duplicate result rows: "
              f"{len(duplicated)}; runs started per job: {sorted(runs.get(j, 0) for j in jobs)}, attempts "
              f"{sorted(attempts.values())}", flush=True)
        for name in before:
            if name in after:
                grew = (after[name] - before[name]) / 1024
                print(f"memory {name}: {before[name] / 1024:.0f} MiB before, {after[name] / 1024:.0f} MiB after "
                      f"({grew:+.0f} MiB)", flush=True)
            else:
                print(f"memory {name}: {before[name] / 1024:.0f} MiB before; killed during the soak", flush=True)
        for name in after:
            if name not in before:
                print(f"memory {name} (started during the soak): {after[name] / 1024:.0f} MiB after", flush=True)
        answers: dict[str, list[float]] = {}
        for upload in uploads:
            answers.setdefault(upload.answer, []).append(upload.seconds)
        sent = sorted(u.sent for u in uploads)
        told = ", ".join(f"{len(t)} x {a} (after {min(t):.0f}-{max(t):.0f} s)" for a, t in sorted(answers.items()))
        print(f"trickling uploads: {len(uploads)} by {args.uploads} uploaders, each sent {sent[0]}-{sent[-1]} bytes "
              f"of {self.files.video.stat().st_size}; answers: {told}", flush=True)
        time.sleep(2.0)  # the server discards the cut uploads' staging files
        print(f"staging files left after the soak: {len(self.d.staging_entries())}", flush=True)

    def _log_lines(self) -> Iterator[str]:
        for log in self.d.logs:
            if log.name.startswith("worker"):
                yield from log.read_text(errors="replace").splitlines()

    def runs_started(self) -> dict[str, int]:
        runs: dict[str, int] = {}
        for line in self._log_lines():
            match = re.search(r"job ([0-9a-f-]{36}) \(\w+\) started", line)
            if match:
                runs[match.group(1)] = runs.get(match.group(1), 0) + 1
        return runs

    def finished_runs(self, job_id: str) -> int:
        return sum(f"job {job_id} succeeded" in line for line in self._log_lines())


def _reason(exc: BaseException) -> str:
    if isinstance(exc, TimeoutError):
        return "timed out"
    text = str(exc)
    match = re.match(r"export answered (\d+)", text)
    if match:
        return f"HTTP {match.group(1)}"
    return exc.__class__.__name__ if not text else text[:60]


if __name__ == "__main__":
    main()
