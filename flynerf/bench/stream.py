"""``flynerf bench stream``: frames drone -> ground over Zenoh, two processes on loopback.

The onboard peer JPEG-encodes photographic 1080p frames (a collage of scikit-image's bundled
photographs, panned a little every frame), stores each one on disk and publishes it with its
pose; the ground peer validates and writes the nerfstudio dataset. In the same run a bare
Zenoh put/subscribe of the very same encoded bytes (no protocol, no disk) gives the baseline.

Latency is capture time (before encoding) -> frame written in the ground's dataset, both
processes reading the same clock. fps is frames in the dataset over first capture -> last
write.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from flynerf.shared.cliargs import image_size

import numpy as np

# Each command imports what it runs inside itself (torch, onnxruntime, Zenoh, MAVSDK, the simulator):
# ``--help`` and every other command load none of it.

__all__ = ["main"]


def _zsettings(port: int, listen: bool):
    from flynerf.shared.zconfig import ZenohSettings

    return ZenohSettings.loopback(port, listen=listen)


def run_onboard(a) -> None:
    import zenoh

    from flynerf.onboard.camera import CapturedImage, d435i_colour_intrinsics
    from flynerf.onboard.link import DroneLink
    from flynerf.onboard.store import CaptureStore
    from flynerf.onboard.stream import FrameStreamer
    from flynerf.shared import geometry
    from flynerf.sim.world.textures import photo_mosaic

    w, h = a.size
    mosaic = photo_mosaic(h + 64, w + 256, seed=1)  # the scene the camera pans over
    intr = d435i_colour_intrinsics(w, h)
    store = CaptureStore(a.work / "store")
    with zenoh.open(_zsettings(a.port, listen=True).to_config()) as session:
        link = DroneLink(session, "bench", store)
        streamer = FrameStreamer(store, link, "bench", "f1", jpeg_quality=90)
        deadline = time.monotonic() + 30
        while not link.ground_listening() and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.3)
        period = 1.0 / a.rate if a.rate > 0 else 0.0
        t_next = time.monotonic()
        for i in range(a.frames):
            if period:
                time.sleep(max(0.0, t_next - time.monotonic()))
                t_next += period
            ox, oy = (i * 3) % 256, (i * 2) % 64
            rgb = np.ascontiguousarray(mosaic[oy : oy + h, ox : ox + w])
            c2w = geometry.look_at_cam2world([10 * np.cos(i / 50), 10 * np.sin(i / 50), 5], [0, 0, 0])
            streamer.capture(CapturedImage(time.time(), intr, rgb=rgb, cam2world=c2w), pose_source="bench")
        streamer.state = "done"
        streamer.publish_status()
        time.sleep(a.linger)
        streamer.close()
        link.close()


def run_ground(a) -> None:
    import zenoh

    from flynerf.ground.ingest import Ingest

    lat, t_written, sizes = [], [], []

    def on_frame(frame, t):
        lat.append(t - frame.t_capture_s)
        t_written.append(t)
        sizes.append(len(frame.image))

    with zenoh.open(_zsettings(a.port, listen=False).to_config()) as session:
        ing = Ingest(session, a.work / "ground", drones=("bench",), on_frame=on_frame).start()
        deadline = time.monotonic() + a.timeout
        while time.monotonic() < deadline and (ing.total_frames() < a.frames or ing.missing()):
            time.sleep(0.01)
        ing.stop()
        stats = ing.stats.to_dict()
    (a.work / "ground.json").write_text(json.dumps(
        {"lat": lat, "t_written": t_written, "sizes": sizes, "stats": stats, "in_dataset": ing.total_frames()}))


def run_baseline_pub(a) -> None:
    import zenoh

    payloads = [p.read_bytes() for p in sorted((a.work / "store" / "f1").glob("*.msgpack"))]
    with zenoh.open(_zsettings(a.port, listen=True).to_config()) as session:
        pub = session.declare_publisher("bench/raw", congestion_control=zenoh.CongestionControl.BLOCK,
                                        reliability=zenoh.Reliability.RELIABLE)
        deadline = time.monotonic() + 30
        while not pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.3)
        for p in payloads:
            pub.put(p)
        time.sleep(a.linger)


def run_baseline_sub(a) -> None:
    import zenoh

    with zenoh.open(_zsettings(a.port, listen=False).to_config()) as session:
        sub = session.declare_subscriber("bench/raw")
        n, nbytes, t0 = 0, 0, None
        deadline = time.monotonic() + a.timeout
        while n < a.frames and time.monotonic() < deadline:
            s = sub.try_recv()
            if s is None:
                time.sleep(0.0005)
                continue
            if t0 is None:
                t0 = time.perf_counter()
            nbytes += len(s.payload.to_bytes())
            n += 1
        dt = time.perf_counter() - t0 if t0 is not None else float("nan")
    # the first sample starts the clock: rate over the n - 1 samples after it
    (a.work / "baseline.json").write_text(json.dumps({"n": n, "bytes": nbytes, "s": dt}))


ROLES = {"onboard": run_onboard, "ground": run_ground, "baseline-pub": run_baseline_pub,
         "baseline-sub": run_baseline_sub}


def _spawn(role: str, a, port: int) -> subprocess.Popen:
    args = [sys.executable, "-m", "flynerf.bench.stream", "--role", role, "--port", str(port),
            "--work", str(a.work), "--frames", str(a.frames), "--size", f"{a.size[0]}x{a.size[1]}",
            "--rate", str(a.rate), "--timeout", str(a.timeout)]
    return subprocess.Popen(args, env={**os.environ, "PYTHONUNBUFFERED": "1"})


def _pair(a, first: str, second: str) -> None:
    from flynerf.shared.zconfig import ZenohSettings  # noqa: F401  (fail early if missing)
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    procs = [_spawn(first, a, port), _spawn(second, a, port)]
    try:
        procs[1].wait(timeout=a.timeout + 30)
        procs[0].wait(timeout=30)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    if any(p.returncode for p in procs):
        raise SystemExit(f"bench stream: a peer failed ({[p.returncode for p in procs]})")


def bench(a) -> dict:
    a.linger = 1.0
    _pair(a, "onboard", "ground")
    g = json.loads((a.work / "ground.json").read_text())
    lat = np.array(g["lat"]) * 1000
    t_first = min(np.array(g["t_written"]) - np.array(g["lat"])) if g["lat"] else float("nan")
    elapsed = max(g["t_written"]) - t_first if g["t_written"] else float("nan")
    store_bytes = sum(p.stat().st_size for p in (a.work / "store" / "f1").glob("*.msgpack"))
    _pair(a, "baseline-pub", "baseline-sub")
    b = json.loads((a.work / "baseline.json").read_text())
    per_msg = b["bytes"] / max(b["n"], 1)
    baseline = (b["bytes"] - per_msg) / b["s"] / 1e6 if b["n"] > 1 else float("nan")
    n_data = g["in_dataset"]
    return {
        "frames_sent": a.frames,
        "frames_stored": len(list((a.work / "store" / "f1").glob("*.msgpack"))),
        "frames_in_dataset": n_data,
        "lost": a.frames - n_data,
        "fetched": g["stats"]["fetched"],
        "fps": round(n_data / elapsed, 2),
        "latency_ms_p50": round(float(np.percentile(lat, 50)), 2),
        "latency_ms_p99": round(float(np.percentile(lat, 99)), 2),
        "mb_per_s": round(store_bytes / elapsed / 1e6, 2),
        "mean_frame_kb": round(float(np.mean(g["sizes"])) / 1e3, 1),
        "baseline_mb_per_s": round(baseline, 2),
        "size": f"{a.size[0]}x{a.size[1]}",
        "rate_hz": a.rate,
    }


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="flynerf bench stream", description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--size", type=image_size, default=(1920, 1080))
    p.add_argument("--rate", type=float, default=0.0, help="capture rate in Hz (0 = as fast as the drone can)")
    p.add_argument("--timeout", type=float, default=120.0)
    p.add_argument("--json", action="store_true", help="print only the JSON line")
    p.add_argument("--work", type=Path, default=None, help="folder for the store and dataset (default: temporary)")
    p.add_argument("--role", choices=list(ROLES), help=argparse.SUPPRESS)
    p.add_argument("--port", type=int, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.role:
        a.linger = 1.0
        ROLES[a.role](a)
        return 0
    with tempfile.TemporaryDirectory(prefix="flynerf-bench-") as tmp:
        a.work = a.work or Path(tmp)
        a.work.mkdir(parents=True, exist_ok=True)
        result = bench(a)
    if not a.json:
        print("bench stream:", file=sys.stderr)
    print(json.dumps(result), flush=True)
    return 0 if result["lost"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
