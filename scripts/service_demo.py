"""The README's first command: the service end to end on a generated surgery, as a user runs it.

1. generates a surgery (`ssts synth`: video, joint log, description; two arms, colon-like);
2. starts the embedded server (`ssts serve`: SQLite, local storage, an in-process worker)
   in OUT/data, and makes a token (`ssts token create`);
3. through the Python client: creates the surgery, uploads the video and the joint log,
   runs the pipeline job (calibrate, train, segment) with a progress bar;
4. downloads the pre-annotations in all four formats and draws overlays of some frames
   (each arm in its colour, from the COCO export over the server's frame JPEGs);
5. stops the server and prints where everything is.

    .venv/bin/python scripts/service_demo.py [--out out/demo] [--surgery colon] [--frames 300]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import urlsplit

import cv2
import numpy as np
from pycocotools import mask as coco_mask

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from clients import Client, ClientError

BIN = Path(sys.executable).parent
FORMATS = {"png-zip": "masks.zip", "coco": "coco.json", "labelstudio": "labelstudio.json", "cvat": "cvat.xml"}
ARM_COLOURS = ((255, 64, 64), (64, 160, 255), (80, 220, 80), (255, 200, 0))  # RGB


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("out/demo"))
    p.add_argument("--surgery", default="colon", choices=("phantom", "colon", "invivo"))
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--public-url", default="http://127.0.0.1:8000",
                   help="the address the exports' links use: where the restarted server answers (default %(default)s)")
    args = p.parse_args()
    public = urlsplit(args.public_url)
    out: Path = args.out.resolve()
    data, surgery_dir, exports, overlays = out / "data", out / "surgery", out / "exports", out / "overlays"
    for folder in (data, exports, overlays):
        folder.mkdir(parents=True, exist_ok=True)

    step(f"generating a {args.surgery}-like surgery ({args.frames} frames) in {surgery_dir}")
    run("synth", "--preset", args.surgery, "--seed", str(args.seed), "--frames", str(args.frames),
        "--out", str(surgery_dir))
    # The demo's own server listens on a free port, but the exports' links name the address that
    # `ssts serve` answers on after the demo, so that labelstudio.json keeps working.
    env = {**os.environ, "SSTS_DATA_DIR": str(data), "SSTS_PUBLIC_URL": args.public_url.rstrip("/")}
    token = run("token", "create", "--org", "demo", "--name", "service-demo", env=env).strip().splitlines()[-1]
    with serve(env, data / "server.log") as url:
        step(f"server at {url} (SQLite, storage and job queue in {data})")
        with Client(url, token) as client:
            description = json.loads((surgery_dir / "surgery.json").read_text())
            surgery = client.surgeries.create(description)
            step(f"surgery {surgery.id}: uploading the video and the joint log")
            video = client.surgeries.upload_video(surgery.id, surgery_dir / "video.mp4")
            client.surgeries.upload_joints(surgery.id, surgery_dir / "joints.csv")
            step(f"video: {video.info['frame_count']} frames of {video.info['width']}x{video.info['height']}; "
                 "running the pipeline (calibrate, train, segment)")
            job = client.jobs.create(surgery.id, "pipeline")
            started = time.monotonic()
            done = client.jobs.wait(job.id)
            step(f"pipeline {done.status} in {time.monotonic() - started:.0f} s: {done.result}")
            calibration = client.calibrations.latest(surgery.id)
            if calibration is not None:
                step(f"T* found with score {calibration.score:.3f} (version {calibration.version})")
            written = {fmt: client.masks.download(surgery.id, fmt, exports / name) for fmt, name in FORMATS.items()}
            picked = [int(i) for i in np.linspace(0, int(video.info["frame_count"]) - 1, 6)]
            drawn = draw_overlays(client, surgery.id, exports / "coco.json", picked, overlays)
    print()
    print("pre-annotations:")
    for fmt, path in written.items():
        print(f"  {fmt:12s} {path}")
    print(f"overlays:        {overlays} ({len(drawn)} frames: {', '.join(p.name for p in drawn)})")
    restart = (f"SSTS_DATA_DIR={data} SSTS_PUBLIC_URL={args.public_url.rstrip('/')} {BIN / 'ssts'} serve "
               f"--host {public.hostname} --port {public.port or 80}")
    print(f"server data:     {data}")
    print(f"token:           {token}")
    print()
    print(f"The images of labelstudio.json link to {args.public_url} (signed, valid for 7 days): they open while")
    print(f"the server runs there. Start it on the demo's data with:\n  {restart}")
    return 0


def step(message: str) -> None:
    print(f"==> {message}", flush=True)


def run(*args: str, env: dict[str, str] | None = None) -> str:
    done = subprocess.run([str(BIN / "ssts"), *args], env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"error: ssts {' '.join(args)} failed: {done.stderr.strip().splitlines()[-1:]}")
    return done.stdout


@contextlib.contextmanager
def serve(env: dict[str, str], log_path: Path) -> Iterator[str]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"http://127.0.0.1:{port}"
    with log_path.open("w") as log:
        server = subprocess.Popen([str(BIN / "ssts"), "serve", "--port", str(port)], env=env, stdout=log,
                                  stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 120
            while True:
                with contextlib.suppress(ClientError), Client(url, "") as probe:
                    if probe.health().get("status") == "ok":
                        break
                if server.poll() is not None or time.monotonic() > deadline:
                    raise SystemExit(f"error: the server did not start; its log: {log_path}")
                time.sleep(0.3)
            yield url
        finally:
            server.terminate()
            server.wait(60)


def draw_overlays(client: Client, surgery_id: str, coco_path: Path, frames: list[int], folder: Path) -> list[Path]:
    """Each picked frame (the server's JPEG) with each arm's mask tinted in its colour and outlined."""
    coco = json.loads(coco_path.read_text())
    names = {c["id"]: c["name"] for c in coco["categories"]}
    by_frame: dict[int, list[dict[str, object]]] = {}
    for ann in coco["annotations"]:
        by_frame.setdefault(int(ann["image_id"]), []).append(ann)
    written = []
    for i in frames:
        jpg = client.frames.download(surgery_id, i, folder / f"frame_{i:06d}.jpg")
        image = cv2.cvtColor(cv2.imread(str(jpg)), cv2.COLOR_BGR2RGB)
        jpg.unlink()
        shown = image.astype(np.float32)
        for ann in by_frame.get(i, []):
            seg = ann["segmentation"]
            assert isinstance(seg, dict)
            mask = coco_mask.decode({"size": seg["size"], "counts": str(seg["counts"]).encode()}).astype(bool)
            colour = np.array(ARM_COLOURS[(int(str(ann["category_id"])) - 1) % len(ARM_COLOURS)], np.float32)
            shown[mask] = 0.55 * shown[mask] + 0.45 * colour
            contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            cv2.drawContours(shown, contours, -1, tuple(float(c) for c in colour), 2)
        picture = np.clip(shown, 0, 255).astype(np.uint8)
        legend = ", ".join(names[int(str(a["category_id"]))] for a in by_frame.get(i, [])) or "no tool"
        cv2.putText(picture, f"frame {i}: {legend}", (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 2)
        path = folder / f"frame_{i:06d}.png"
        cv2.imwrite(str(path), cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
        written.append(path)
    return written


if __name__ == "__main__":
    raise SystemExit(main())
