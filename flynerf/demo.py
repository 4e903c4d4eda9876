"""``flynerf demo``: the loopback demo.

Until the two-flight mission lands, the demo is the streaming half of it: a simulated drone
(the onboard agent's streamer, a synthetic camera, its capture store) and a ground station's
ingest run as two processes that talk over Zenoh on loopback, and the ground writes a
nerfstudio-format dataset. It ends by printing where the dataset is and what arrived.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["main"]


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="flynerf demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("demo-out"), help="folder for the drone's store and the dataset")
    p.add_argument("--frames", type=int, default=120)
    p.add_argument("--size", default="640x360")
    p.add_argument("--rate", type=float, default=30.0)
    p.add_argument("--json", action="store_true", help="print one JSON line of results at the end")
    a = p.parse_args(argv)
    port = _port()
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    z = ["--no-multicast-scouting"]
    flight = time.strftime("flight-%Y%m%d-%H%M%S")
    ground_dir, store_dir = a.out / "ground", a.out / "drone-store"
    t0 = time.monotonic()
    ground = subprocess.Popen([sys.executable, "-m", "flynerf", "ground", "ingest", "--out", str(ground_dir),
                               "--connect", f"tcp/127.0.0.1:{port}", *z, "--timeout", "600"], env=env)
    drone = subprocess.Popen([sys.executable, "-m", "flynerf", "onboard", "stream", "--drone", "drone1",
                              "--flight", flight, "--store", str(store_dir), "--frames", str(a.frames),
                              "--size", a.size, "--rate", str(a.rate), "--wait-ground", "10",
                              "--linger", "3", "--listen", f"tcp/127.0.0.1:{port}", *z], env=env)
    meta = ground_dir / "drone1" / flight / "meta"
    try:
        while drone.poll() is None:
            n = len(list(meta.glob("[0-9]*.json"))) if meta.is_dir() else 0
            print(f"\rdemo: {n}/{a.frames} frames in the ground dataset", end="", file=sys.stderr, flush=True)
            time.sleep(0.2)
        print(file=sys.stderr)
    finally:
        if drone.poll() is None:
            drone.terminate()
        ground.send_signal(signal.SIGTERM)
        ground.wait(timeout=30)
    stats = json.loads((ground_dir / "ingest_stats.json").read_text())
    n = stats["flights"].get(f"drone1/{flight}", 0)
    result = {"frames_sent": a.frames, "frames_in_dataset": n, "lost": a.frames - n,
              "dataset": str(ground_dir / "drone1" / flight / "transforms.json"),
              "mission_dataset": str(ground_dir / "transforms.json"), "wall_s": round(time.monotonic() - t0, 1)}
    if a.json:
        print(json.dumps(result))
    else:
        print(f"demo: {n} of {a.frames} frames arrived; dataset: {result['dataset']}")
    return 0 if result["lost"] == 0 and drone.returncode == 0 else 1
