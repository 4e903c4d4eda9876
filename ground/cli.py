"""``flynerf ground ...``: the ground station's commands."""

from __future__ import annotations

import argparse
import logging
import signal
import threading
import time
from pathlib import Path

__all__ = ["main"]


def build_parser() -> argparse.ArgumentParser:
    from flynerf.shared.zconfig import add_zenoh_args

    p = argparse.ArgumentParser(prog="flynerf ground", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("ingest", help="receive frames from drones and write nerfstudio datasets")
    s.add_argument("--out", type=Path, required=True, help="mission folder")
    s.add_argument("--drone", action="append", default=[], help="drone id to follow (repeatable; default all)")
    s.add_argument("--until-frames", type=int, default=0, help="exit once this many frames are in the datasets")
    s.add_argument("--timeout", type=float, default=0.0, help="exit after S seconds (0 = run until SIGTERM)")
    s.add_argument("--no-fsync", action="store_true", help="skip fsync (faster, less durable)")
    add_zenoh_args(s)
    return p


def ingest(a) -> int:
    from flynerf.shared.zconfig import open_session, settings_from_args

    from .ingest import Ingest

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    t0 = time.monotonic()
    with open_session(settings_from_args(a)) as session:
        ing = Ingest(session, a.out, tuple(a.drone) or ("*",), fsync=not a.no_fsync).start()
        print(f"ingest: writing to {a.out}", flush=True)
        while not stop.wait(0.05):
            if a.until_frames and ing.total_frames() >= a.until_frames and not ing.missing():
                break
            if a.timeout and time.monotonic() - t0 > a.timeout:
                break
        ing.stop()
        s = ing.stats
        print(f"ingest: {s.written} written ({s.fetched} fetched), {s.duplicates} duplicates, "
              f"{s.rejected} rejected", flush=True)
    return 0


def main(argv: list[str]) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    a = build_parser().parse_args(argv)
    if a.cmd == "ingest":
        return ingest(a)
    return 2
