"""``flynerf onboard ...``: the drone's commands (light: no torch, nothing from ground/)."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time
from pathlib import Path

from flynerf.shared.cliargs import image_size

__all__ = ["main"]


def _parse_seqs(text: str) -> frozenset[int]:
    try:
        return frozenset(int(x) for x in text.split(",") if x)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--skip takes comma-separated integers, got {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    from flynerf.shared.zconfig import add_zenoh_args

    p = argparse.ArgumentParser(prog="flynerf onboard", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("stream", help="capture frames from a source, store them and stream them")
    s.add_argument("--drone", default="drone1", help="drone id (the key prefix flynerf/<drone>/...)")
    s.add_argument("--flight", default="flight1", help="flight id")
    s.add_argument("--store", type=Path, required=True, help="capture store folder")
    s.add_argument("--quota-mb", type=float, default=None, help="capture store disk quota")
    s.add_argument("--source", default="synthetic", help="'synthetic' or 'replay:PATH' (a transforms.json dataset)")
    s.add_argument("--frames", type=int, default=100, help="frames to capture (synthetic source)")
    s.add_argument("--size", type=image_size, default=(640, 360), help="synthetic image size WxH")
    s.add_argument("--rate", type=float, default=10.0, help="capture rate in Hz (0 = as fast as possible)")
    s.add_argument("--jpeg-quality", type=int, default=90)
    s.add_argument("--skip", type=_parse_seqs, default=frozenset(), help="seqs to store but not publish (tests)")
    s.add_argument("--wait-ground", type=float, default=0.0, help="wait up to S seconds for a ground subscriber")
    s.add_argument("--linger", type=float, default=5.0, help="keep serving the store S seconds after the last frame")
    add_zenoh_args(s)
    return p


def _open_source(a):
    from .camera import ReplayCamera, SyntheticCamera

    if a.source == "synthetic":
        return SyntheticCamera(a.size[0], a.size[1], n_frames=a.frames, rate_hz=a.rate)
    if a.source.startswith("replay:"):
        return ReplayCamera(a.source.removeprefix("replay:"), rate_hz=a.rate)
    raise SystemExit(f"flynerf onboard: unknown --source {a.source!r} (synthetic or replay:PATH)")


def stream(a) -> int:
    from flynerf.shared.zconfig import open_session, settings_from_args

    from .camera import iterate
    from .link import DroneLink
    from .store import CaptureStore, StoreFullError
    from .stream import FrameStreamer

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    source = _open_source(a)
    quota = None if a.quota_mb is None else int(a.quota_mb * 1e6)
    store = CaptureStore(a.store, quota_bytes=quota)
    with open_session(settings_from_args(a)) as session:
        link = DroneLink(session, a.drone, store)
        streamer = FrameStreamer(store, link, a.drone, a.flight, a.jpeg_quality, a.skip)
        deadline = time.monotonic() + a.wait_ground
        while not link.ground_listening() and time.monotonic() < deadline and not stop.is_set():
            time.sleep(0.02)
        streamer.state = "streaming"
        n = 0
        try:
            for img in iterate(source):
                if stop.is_set():
                    break
                streamer.capture(img)
                n += 1
        except StoreFullError as e:
            streamer.state, streamer.message = "store_full", str(e)
            print(f"flynerf onboard: capture stopped: {e}", file=sys.stderr)
        if streamer.state == "streaming":
            streamer.state = "done"
        streamer.publish_status()
        print(f"captured {n} frames, published {streamer.published}, stored {store.count(a.flight)}", flush=True)
        stop.wait(a.linger)
        streamer.close()
        link.close()
    return 1 if streamer.state == "store_full" else 0


def main(argv: list[str]) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    a = build_parser().parse_args(argv)
    if a.cmd == "stream":
        return stream(a)
    return 2
