"""The service's own figures, over HTTP on loopback against `ssts serve`.

- upload: a generated surgery video remuxed to about `--video-gb` GB (the clip repeated, as a
  long recording at the clip's bit rate), streamed with PUT; throughput (MB/s) until the last
  byte is sent and until the server answered (its check of the video included), and the
  growth of the server's resident memory (peak during the upload minus before).
- pipeline: a 300-frame generated surgery uploaded, one pipeline job (calibrate, train,
  segment, the defaults; `--quick`: one search iteration, one epoch, so its masks and export
  bodies are smaller than the defaults'), timed from the first
  upload byte to the pre-annotations; meanwhile `/healthz` is polled every 50 ms and its
  latency reported per phase (idle first).
- burst: `--burst` requests (200) sent at once, each on a connection of its own, every one
  token-checked and reading or writing the path's surgery (its list, itself, its calibration, a
  change of its settings): far more than the database pool has connections and the thread pool
  has threads. Prints their statuses (and timeouts) and the time until the last was answered.
- export: the pipeline's 300-frame segmentation downloaded in each format by 50 concurrent
  clients (a bare HTTP/1.1 client, kept-alive connections); latency p50 and p99 per format
  (after one untimed request on every connection, the first one's time printed as the cold
  figure: with `--workers N` each API process has its own cache), once as clients that accept
  gzip ask (`Accept-Encoding: gzip, deflate`, what httpx, requests, browsers and Label Studio
  send) and once as clients that do not (curl without `--compressed`). Each load is followed
  by the same load against the floor: uvicorn, run as `ssts serve` runs it (its log format,
  access log on and written to a file, as many processes), answering every request with a
  fixed body of that export's size from a bare ASGI app, none of our code. Each export's line
  gives its p50 and p99 beside the floor's and their ratio (target: p50 within 1.3 times the
  floor with one process), and beside FastAPI's floor: the same body from a FastAPI app with
  one `async def` route and nothing else, the least any FastAPI app pays. With the latencies, the CPU time of
  a request: the server's (its process tree, from /proc) and the load generator's own, which
  shares the cores (it runs on uvloop and reads every answer into one reused buffer, the
  least a client can spend). Each load runs `--repeats` times, alternating with its floors,
  and the median of its p50s and p99s is printed.

    .venv/bin/python bench/service.py [--parts upload,pipeline,export] [--video-gb 1.0]
    .venv/bin/python bench/service.py --parts export --quick        # about 3 minutes on 2 cores
    .venv/bin/python bench/service.py --parts burst                 # seconds
    .venv/bin/python bench/service.py --parts pipeline,export --workers 2   # `ssts serve --workers 2`
"""

from __future__ import annotations

import argparse
import asyncio
import collections
import contextlib
import itertools
import json
import os
import platform
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any, cast

import av
import httpx
import uvloop

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ssts_engine.synth import generate, preset, write_synthetic_surgery

BIN = Path(sys.executable).parent
FORMATS = ("png-zip", "coco", "labelstudio", "cvat")
MB = 1e6


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--parts", default="upload,pipeline,export")
    p.add_argument("--video-gb", type=float, default=1.0)
    p.add_argument("--surgery", default="colon", choices=("phantom", "colon", "invivo"))
    p.add_argument("--clients", type=int, default=50)
    p.add_argument("--requests", type=int, help="requests per client and format (default 10, --quick 4)")
    p.add_argument("--repeats", type=int,
                   help="runs of each export load and of its floor, alternating, and their median "
                   "(default 3, --quick 1)")
    p.add_argument("--burst", type=int, default=200, help="requests sent at once by --parts burst")
    p.add_argument("--workers", type=int, default=1, help="API processes: `ssts serve --workers N` (the floor's too)")
    p.add_argument("--quick", action="store_true",
                   help="the pipeline with its smallest params (one search iteration, one epoch; still 300 frames "
                   "segmented) and each load once with 4 requests a client")
    args = p.parse_args()
    requests = args.requests or (4 if args.quick else 10)
    repeats = args.repeats or (1 if args.quick else 3)
    parts = set(args.parts.split(","))
    if args.workers > 1 and "upload" in parts:
        p.error("the upload's memory is one API process's: run --parts upload with --workers 1")
    print(f"machine: {platform.node()} {platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}; {machine_speed()}")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        files = write_synthetic_surgery(generate(preset(args.surgery, seed=0, frame_count=300)), folder / "surgery")
        description = json.loads(files.surgery.read_text())
        with serve(folder / "data", args.workers) as (base, pid, token):
            http = httpx.Client(base_url=base, headers={"Authorization": f"Bearer {token}"}, timeout=600)
            if "upload" in parts:
                long = folder / "long.mp4"
                repeat_video(files.video, long, int(args.video_gb * 1e9))
                bench_upload(http, pid, description, long)
                long.unlink()
            if "burst" in parts:
                bench_burst(http, base, token, description, args.burst)
            surgery_id = None
            if "pipeline" in parts or "export" in parts:
                surgery_id = bench_pipeline(http, base, description, files.video, files.joints, args.quick)
            if "export" in parts and surgery_id is not None:
                bench_export(base, pid, token, surgery_id, args.clients, requests, repeats, args.workers)


@contextlib.contextmanager
def serve(data_dir: Path, workers: int = 1) -> Iterator[tuple[str, int, str]]:
    """`ssts serve` (embedded defaults: SQLite, local storage, an in-process worker) on a free port."""
    env = {**os.environ, "SSTS_DATA_DIR": str(data_dir)}
    token = subprocess.run(
        [BIN / "ssts", "token", "create", "--org", "bench"], env=env, check=True, capture_output=True, text=True
    ).stdout.strip().splitlines()[-1]
    port = free_port()
    log = open(data_dir / "server.log", "w")  # noqa: SIM115 - closed below
    server = subprocess.Popen(
        [BIN / "ssts", "serve", "--port", str(port), "--workers", str(workers)], env=env, stdout=log,
        stderr=subprocess.STDOUT,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        wait_until_up(f"{base}/healthz", server, f"the server did not start; see {data_dir / 'server.log'}")
        yield base, server.pid, token
    finally:
        server.terminate()
        server.wait(30)
        log.close()


def wait_until_up(url: str, server: subprocess.Popen[Any], failure: str) -> None:
    """Until `url` answers 200; SystemExit(failure) if `server` exits or a minute passes."""
    deadline = time.monotonic() + 60
    while True:
        with contextlib.suppress(httpx.TransportError):
            if httpx.get(url, timeout=5).status_code == 200:
                return
        if time.monotonic() > deadline or server.poll() is not None:
            raise SystemExit(failure)
        time.sleep(0.2)


def machine_speed() -> str:
    """Two probes to compare runs by: this machine's speed has been seen to change within a session."""
    started = time.perf_counter()
    sum(i * i for i in range(10**7))
    python_s = time.perf_counter() - started
    block = bytearray(2_840_000)
    started = time.perf_counter()
    for _ in range(200):
        bytes(block)
    copy = 200 * len(block) / (time.perf_counter() - started)
    return f"probes: 10^7 squares summed in Python {python_s:.2f} s, a 2.84 MB copy at {copy / 1e9:.1f} GB/s"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def cpu_seconds(pid: int) -> float:
    """User and system CPU time of `pid` and every process below it (the API processes of
    `--workers N`), from /proc."""
    tick = os.sysconf("SC_CLK_TCK")
    stats: dict[int, tuple[int, float]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            with contextlib.suppress(OSError):
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
                stats[int(entry.name)] = (int(fields[1]), (int(fields[11]) + int(fields[12])) / tick)
    tree: set[int] = set()
    grown = {pid}
    while grown != tree:  # down to the last descendant
        tree = grown
        grown = tree | {p for p, (parent, _) in stats.items() if parent in tree}
    return sum(stats[p][1] for p in tree if p in stats)


def repeat_video(clip: Path, out: Path, target_bytes: int) -> None:
    """`clip`'s packets again and again, timestamps shifted, until the file holds `target_bytes`:
    a long recording at the clip's bit rate, made without encoding."""
    with av.open(str(clip)) as source:
        stream = source.streams.video[0]
        packets = [p for p in source.demux(stream) if p.size > 0]
        tb = stream.time_base
        assert tb is not None
        step = max(p.pts for p in packets if p.pts is not None) + (packets[1].pts or 0) - (packets[0].pts or 0)
        with av.open(str(out), "w", format="mp4") as sink:
            target = sink.add_stream_from_template(stream)
            written, rep = 0, 0
            while written < target_bytes:
                for packet in packets:
                    packet.stream = target
                    shift = rep * step
                    packet.pts = None if packet.pts is None else packet.pts + shift
                    packet.dts = None if packet.dts is None else packet.dts + shift
                    sink.mux(packet)
                    written += packet.size
                    packet.pts = None if packet.pts is None else packet.pts - shift
                    packet.dts = None if packet.dts is None else packet.dts - shift
                rep += 1
    seconds = float(Fraction(rep * step) * tb)
    print(f"video: {out.stat().st_size / MB:.0f} MB, {rep} x {clip.name} = {seconds / 60:.1f} min at "
          f"{out.stat().st_size * 8 / seconds / 1e6:.1f} Mbit/s")


def rss_kib(pid: int, field: str = "VmRSS") -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"no {field} for process {pid}")


def bench_upload(http: httpx.Client, pid: int, description: dict[str, Any], video: Path) -> None:
    surgery_id = http.post("/v1/surgeries", json=description).raise_for_status().json()["id"]
    size = video.stat().st_size
    before = rss_kib(pid)
    Path(f"/proc/{pid}/clear_refs").write_text("5")  # resets the peak (VmHWM) to now
    sent_at: list[float] = []
    # Read before the clock starts: the figure is the server's, not this client's disk (a machine
    # that pages cold file pages out, as DAMON's pageout does on some, reads the file back at the
    # disk's speed: 105 MB/s here once).
    data = memoryview(video.read_bytes())

    def body() -> Iterator[bytes]:
        for start in range(0, size, 1 << 20):
            yield bytes(data[start:start + (1 << 20)])
        sent_at.append(time.perf_counter())

    started = time.perf_counter()
    response = http.put(f"/v1/surgeries/{surgery_id}/video", content=body(),
                        headers={"Content-Length": str(size), "Content-Type": "video/mp4"})
    answered = time.perf_counter()
    response.raise_for_status()
    peak = rss_kib(pid, "VmHWM")
    info = response.json()["info"]
    print(f"upload: {size / MB:.0f} MB, {info['frame_count']} frames; sent in {sent_at[0] - started:.1f} s "
          f"({size / MB / (sent_at[0] - started):.0f} MB/s), answered after {answered - started:.1f} s "
          f"({size / MB / (answered - started):.0f} MB/s, the server's check of the video included)")
    print(f"upload: server memory {before / 1024:.0f} MiB before, peak {peak / 1024:.0f} MiB: "
          f"grew {(peak - before) / 1024:.0f} MiB")
    http.delete(f"/v1/surgeries/{surgery_id}").raise_for_status()


def bench_burst(http: httpx.Client, base: str, token: str, description: dict[str, Any], count: int) -> None:
    surgery_id = http.post("/v1/surgeries", json=description).raise_for_status().json()["id"]
    mix: list[tuple[str, str, dict[str, Any] | None]] = [
        ("GET", "/v1/surgeries", None),
        ("GET", f"/v1/surgeries/{surgery_id}", None),
        ("GET", f"/v1/surgeries/{surgery_id}/calibration", None),
        ("PATCH", f"/v1/surgeries/{surgery_id}", {"auto_retrain_after": 5}),
    ]

    async def burst() -> tuple[list[str], float]:
        limits = httpx.Limits(max_connections=count, max_keepalive_connections=0)
        headers = {"Authorization": f"Bearer {token}"}
        async with httpx.AsyncClient(base_url=base, headers=headers, timeout=120, limits=limits) as client:

            async def one(i: int) -> str:
                method, path, body = mix[i % len(mix)]
                try:
                    return str((await client.request(method, path, json=body)).status_code)
                except httpx.TimeoutException:
                    return "timed out after 120 s"

            started = time.perf_counter()
            outcomes = await asyncio.gather(*(one(i) for i in range(count)))
            return list(outcomes), time.perf_counter() - started

    outcomes, took = asyncio.run(burst())
    counted = ", ".join(f"{n} x {outcome}" for outcome, n in collections.Counter(outcomes).most_common())
    print(f"burst: {count} token-checked requests at once: {counted}; the last answered after {took:.2f} s")
    http.delete(f"/v1/surgeries/{surgery_id}").raise_for_status()


# --quick: the smallest pipeline that still segments every frame (its masks are poor: the export's
# latency is what is measured, and its size is printed with it).
QUICK_PIPELINE: dict[str, Any] = {
    "calibrate": {"frames": "0-4", "iterations": 1, "refine": False}, "train": {"epochs": 1},
    "on_failed_calibration": "continue",
}


def bench_pipeline(
    http: httpx.Client, base: str, description: dict[str, Any], video: Path, joints: Path, quick: bool = False
) -> str:
    idle = poll_health(base, 3.0)
    started = time.perf_counter()
    surgery_id = http.post("/v1/surgeries", json=description).raise_for_status().json()["id"]
    http.put(f"/v1/surgeries/{surgery_id}/video", content=video.read_bytes()).raise_for_status()
    http.put(f"/v1/surgeries/{surgery_id}/joints", content=joints.read_bytes()).raise_for_status()
    params = QUICK_PIPELINE if quick else {}
    job = http.post(f"/v1/surgeries/{surgery_id}/jobs", json={"kind": "pipeline", "params": params})
    job.raise_for_status()
    job_id = job.json()["id"]
    latencies: dict[str, list[float]] = {}
    phase = ["queued"]
    stop = threading.Event()

    def health() -> None:
        with httpx.Client(base_url=base, timeout=30) as h:
            while not stop.is_set():
                t0 = time.perf_counter()
                h.get("/healthz").raise_for_status()
                latencies.setdefault(phase[0], []).append(time.perf_counter() - t0)
                time.sleep(0.05)

    poller = threading.Thread(target=health, daemon=True)
    poller.start()
    while True:
        state = http.get(f"/v1/jobs/{job_id}").raise_for_status().json()
        phase[0] = state["phase"] or state["status"]
        if state["status"] in ("succeeded", "failed", "cancelled"):
            break
        time.sleep(0.5)
    done = time.perf_counter()
    stop.set()
    poller.join()
    if state["status"] != "succeeded":
        raise SystemExit(f"the pipeline job {state['status']}: {state['error']}")
    for fmt in FORMATS:
        http.get(f"/v1/surgeries/{surgery_id}/masks", params={"format": fmt}).raise_for_status()
    exported = time.perf_counter()
    print(f"pipeline{' (--quick)' if quick else ''}: 300 frames, upload to pre-annotations {exported - started:.0f} s "
          f"(job {done - started:.0f} s, the four exports {exported - done:.1f} s)")
    print(f"healthz idle: {summary(idle)}")
    for name, values in latencies.items():
        print(f"healthz during {name}: {summary(values)}")
    return str(surgery_id)


def poll_health(base: str, seconds: float) -> list[float]:
    out: list[float] = []
    with httpx.Client(base_url=base, timeout=30) as h:
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            t0 = time.perf_counter()
            h.get("/healthz").raise_for_status()
            out.append(time.perf_counter() - t0)
            time.sleep(0.05)
    return out


def summary(values: list[float]) -> str:
    ms = sorted(v * 1000 for v in values)
    return (f"n={len(ms)} p50 {percentile(ms, 50):.1f} ms, p99 {percentile(ms, 99):.1f} ms, "
            f"max {ms[-1]:.1f} ms")


def percentile(sorted_values: list[float], q: float) -> float:
    if len(sorted_values) == 1:
        return sorted_values[0]
    return statistics.quantiles(sorted_values, n=100, method="inclusive")[int(q) - 1] if q < 100 else sorted_values[-1]


class _KeptAliveGet(asyncio.BufferedProtocol):
    """One kept-alive HTTP/1.1 connection that sends the same GET again and again, and counts
    each answer's body bytes as they arrive instead of collecting them: a load generator on the
    server's own two cores must cost far less per request than the server, or it is what the
    benchmark measures (httpx costs more than our handler; asyncio streams that assemble a
    1 MB body, about as much). The kernel copies each answer into `buffer`, which every
    connection shares (each chunk is counted before the next is read), so no bytes object is
    made per chunk."""

    def __init__(self, request: bytes, buffer: bytearray) -> None:
        self.request = request
        self.buffer = buffer
        self.view = memoryview(buffer)
        self.transport: asyncio.Transport | None = None
        self._head = bytearray()  # a head that a read ended inside
        self._remaining = -1  # body bytes still to come; -1 while reading the head
        self._status = 0
        self._size = 0
        self._error = b""
        self._answer: asyncio.Future[int] | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.Transport, transport)  # uvloop's is one, not a subclass

    async def get(self) -> int:
        """Send the request; the body's size once it has all arrived."""
        assert self.transport is not None
        self._answer = asyncio.get_running_loop().create_future()
        self.transport.write(self.request)
        return await self._answer

    def get_buffer(self, sizehint: int) -> memoryview:
        return self.view

    def buffer_updated(self, nbytes: int) -> None:
        if self._remaining < 0:
            self._read_head(nbytes)
        else:
            self._count(self.view[:nbytes])

    def _read_head(self, nbytes: int) -> None:
        """The head is looked for in place; it is copied only where a read ends inside it."""
        read = self._head + self.view[:nbytes] if self._head else self.buffer
        size = len(read) if self._head else nbytes
        end = read.find(b"\r\n\r\n", 0, size)
        if end < 0:
            self._head = bytearray(read[:size])
            return
        self._head = bytearray()
        head = bytes(read[:end])
        self._status = int(head.split(b" ", 2)[1])
        self._size = self._remaining = next(
            int(line.split(b":", 1)[1]) for line in head.split(b"\r\n")
            if line.lower().startswith(b"content-length:"))
        self._error = b""
        self._count(memoryview(read)[end + 4:size])

    def _count(self, chunk: memoryview) -> None:
        if self._status != 200 and len(self._error) < 300:
            self._error += chunk[:300]
        self._remaining -= len(chunk)
        if self._remaining == 0 and self._answer is not None:
            self._remaining = -1
            if self._status != 200:
                self._answer.set_exception(SystemExit(f"export answered {self._status}: {self._error[:300]!r}"))
            else:
                self._answer.set_result(self._size)

    def connection_lost(self, exc: Exception | None) -> None:
        if self._answer is not None and not self._answer.done():
            self._answer.set_exception(SystemExit(f"the server closed the connection: {exc}"))


@dataclass(frozen=True)
class Load:
    """One format's run: the first (cold) request, the timed ones, and CPU per timed request."""

    cold_s: float
    times_s: list[float]
    size: int
    server_cpu_ms: float  # the server's process tree
    client_cpu_ms: float  # this load generator

    def percentile_ms(self, q: float) -> float:
        return percentile(sorted(t * 1000 for t in self.times_s), q)

    def line(self, clients: int, requests: int) -> str:
        return (f"{self.size / 1e3:.0f} kB, cold {self.cold_s * 1000:.0f} ms; {clients} clients x {requests}: "
                f"p50 {self.percentile_ms(50):.1f} ms, p99 {self.percentile_ms(99):.1f} ms; CPU a request: server "
                f"{self.server_cpu_ms:.2f} ms, load generator {self.client_cpu_ms:.2f} ms")


def load(host: str, port: int, server_pid: int, request: bytes, clients: int, requests: int) -> Load:
    """`clients` kept-alive connections sending `request` `requests` times each, side by side."""

    async def run() -> Load:
        loop = asyncio.get_running_loop()
        buffer = bytearray(1 << 20)
        connections = [(await loop.create_connection(lambda: _KeptAliveGet(request, buffer), host, port))[1]
                       for _ in range(clients)]
        t0 = time.perf_counter()
        size = await connections[0].get()
        cold = time.perf_counter() - t0
        # One untimed request on every other connection too: with several API processes, each
        # has a cache of its own, and a connection stays with the process that accepted it.
        await asyncio.gather(*(c.get() for c in connections[1:]))
        times: list[float] = []

        async def client(connection: _KeptAliveGet) -> None:
            for _ in range(requests):
                t = time.perf_counter()
                await connection.get()
                times.append(time.perf_counter() - t)

        server_before, client_before = cpu_seconds(server_pid), time.process_time()
        await asyncio.gather(*(client(c) for c in connections))
        server_ms = 1000 * (cpu_seconds(server_pid) - server_before) / len(times)
        client_ms = 1000 * (time.process_time() - client_before) / len(times)
        for c in connections:
            assert c.transport is not None
            c.transport.close()
        return Load(cold, times, size, server_ms, client_ms)

    return uvloop.run(run())  # the loop `ssts serve` runs on: C, not the selector loop's Python


def bench_export(
    base: str, server_pid: int, token: str, surgery_id: str, clients: int, requests: int, repeats: int, workers: int
) -> None:
    """Each format both ways, each load followed by its floors (`floor_app` and `fastapi_floor_app`,
    a body of the same size)."""
    host, port = base.removeprefix("http://").split(":")
    table = []
    with floor_server(workers, "floor_app") as floor, floor_server(workers, "fastapi_floor_app") as framework:
        for fmt, accept in itertools.product(FORMATS, ("gzip, deflate", "identity")):
            request = (f"GET /v1/surgeries/{surgery_id}/masks?format={fmt} HTTP/1.1\r\nHost: {host}:{port}\r\n"
                       f"Authorization: Bearer {token}\r\nAccept-Encoding: {accept}\r\n\r\n").encode()
            ours: list[Load] = []
            floors: list[Load] = []
            frameworks: list[Load] = []
            for _ in range(repeats):
                ours.append(load(host, int(port), server_pid, request, clients, requests))
                for (floor_port, floor_pid), runs in ((floor, floors), (framework, frameworks)):
                    fixed = f"GET /{ours[0].size} HTTP/1.1\r\nHost: 127.0.0.1:{floor_port}\r\n\r\n".encode()
                    runs.append(load("127.0.0.1", floor_port, floor_pid, fixed, clients, requests))
            name = f"export {fmt} ({accept.split(',')[0]})"
            report(name, ours, clients, requests)
            report(f"{name}, floor", floors, clients, requests)
            report(f"{name}, FastAPI's floor", frameworks, clients, requests)
            (p50, p99), (floor_p50, floor_p99) = median_percentiles(ours), median_percentiles(floors)
            framework_p50, _ = median_percentiles(frameworks)
            table.append(
                f"| {fmt} | {accept.split(',')[0]} | {ours[0].size / 1e3:.0f} kB | {p50:.1f} | {floor_p50:.1f} | "
                f"**{p50 / floor_p50:.2f}x** | {p99:.1f} | {floor_p99:.1f} | {p99 / floor_p99:.2f}x | "
                f"{framework_p50:.1f} | {framework_p50 / floor_p50:.2f}x |")
    print(f"\nexports beside the floor: {clients} clients x {requests} requests, {workers} API process(es), "
          f"median of {repeats} run(s); target: p50 within 1.3x the floor with one process")
    print("| format | encoding | body | p50 ms | floor p50 ms | p50 ratio | p99 ms | floor p99 ms | p99 ratio "
          "| FastAPI's floor p50 ms | its ratio |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for line in table:
        print(line, flush=True)


@contextlib.contextmanager
def floor_server(workers: int, factory: str) -> Iterator[tuple[int, int]]:
    """uvicorn as `ssts serve` runs it (`workers` processes under its supervisor, its log format
    with the access log, proxy headers) serving the app of `factory`, a function of this
    module: (port, pid)."""
    port = free_port()
    code = ("import uvicorn; from server.logs import LOG_CONFIG; "
            f"uvicorn.run('service:{factory}', factory=True, app_dir={str(Path(__file__).parent)!r}, "
            f"host='127.0.0.1', port={port}, workers={workers}, log_config=LOG_CONFIG, proxy_headers=True)")
    # Its access log goes to a file, as `serve`'s does: a line written to /dev/null costs less.
    with tempfile.TemporaryFile("w") as log:
        server = subprocess.Popen([sys.executable, "-c", code], cwd=Path(__file__).resolve().parents[1],
                                  stdout=log, stderr=subprocess.STDOUT)
        try:
            wait_until_up(f"http://127.0.0.1:{port}/1", server, "the floor server did not start")
            yield port, server.pid
        finally:
            server.terminate()
            server.wait(30)


def floor_app() -> Any:
    """A bare ASGI app, none of ours: `GET /N` answers N bytes, made on the first request for N
    (an untimed one: `load` sends one on every connection before the clock starts)."""
    bodies: dict[str, tuple[list[tuple[bytes, bytes]], bytes]] = {}

    async def app(scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            return
        path = scope["path"]
        if path not in bodies:
            size = int(path.strip("/"))
            bodies[path] = ([(b"content-type", b"application/json"), (b"content-length", str(size).encode())],
                            b"x" * size)
        head, body = bodies[path]
        await send({"type": "http.response.start", "status": 200, "headers": head})
        await send({"type": "http.response.body", "body": body})

    return app


def fastapi_floor_app() -> Any:
    """The least a FastAPI app pays: one `async def` route, no middleware, no dependency, `GET
    /N` answering N bytes (made once per N) as a plain `Response`."""
    from fastapi import FastAPI, Response

    app = FastAPI(openapi_url=None, docs_url=None, redoc_url=None)
    bodies: dict[int, bytes] = {}

    @app.get("/{size}")
    async def fixed(size: int) -> Response:
        if size not in bodies:
            bodies[size] = b"x" * size
        return Response(bodies[size], media_type="application/json")

    return app


def median_percentiles(runs: list[Load]) -> tuple[float, float]:
    return (statistics.median(run.percentile_ms(50) for run in runs),
            statistics.median(run.percentile_ms(99) for run in runs))


def report(name: str, runs: list[Load], clients: int, requests: int) -> None:
    """Each run's line, then the median of their p50s and p99s."""
    for run in runs:
        print(f"{name}: {run.line(clients, requests)}", flush=True)
    if len(runs) > 1:
        p50, p99 = median_percentiles(runs)
        print(f"{name}: median of {len(runs)} runs: p50 {p50:.1f} ms, p99 {p99:.1f} ms", flush=True)


if __name__ == "__main__":
    main()
