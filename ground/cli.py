"""``flynerf ground ...``: the ground station's commands."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import threading
import time
from pathlib import Path

from flynerf.shared.cliargs import floats

from .evaluator import Scorer, default_model_path
from .ingest import Ingest
from .mission import Mission, MissionConfig, MissionError, place, preset
from .settings import SettingsError, parse_sets

# Each command imports what it runs inside itself (torch, onnxruntime, Zenoh, MAVSDK, the simulator):
# ``--help`` and every other command load none of it.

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

    r = sub.add_parser("run", help="the long-running station: ingest, training, planning, plans for one or many drones")
    r.add_argument("--config", type=Path, required=True, help="station config, JSON5 (see deploy/ground/station.json5)")
    r.add_argument("--exit-when-done", action="store_true", help="exit once every drone's mission has ended")

    m = sub.add_parser("mission", help="the two-flight mission: survey -> train -> plan -> flight II -> report")
    add_mission_args(m)
    return p


def add_mission_args(m: argparse.ArgumentParser) -> None:
    """The mission command's options (``flynerf experiment mission`` adds its own to them)."""
    from flynerf.shared.zconfig import add_zenoh_args

    m.add_argument("--out", type=Path, required=True, help="mission folder (a rerun skips finished stages)")
    m.add_argument("--drone", default="drone1")
    m.add_argument("--station", default="ground1", help="this ground station's id (the drone checks it)")
    m.add_argument("--plan-key", type=Path, default=None,
                   help="this station's private key (from 'flynerf keys new') to sign plans with")
    m.add_argument("--evaluator", type=Path, default=None, help="evaluator ONNX model (default: the shipped one)")
    m.add_argument("--quality", default="default", help="preset: quick, default or full")
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--geofence", type=floats(6), default=None, help="x0,y0,z0,x1,y1,z1: where the drone may fly")
    m.add_argument("--roi", type=floats(6), default=None, help="x0,y0,z0,x1,y1,z1: the region to reconstruct")
    m.add_argument("--look-at", type=floats(3), default=None, help="x,y,z the candidate views face")
    m.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="override a mission setting")
    m.add_argument("--json", action="store_true", help="print the report's key numbers as one JSON line")
    m.add_argument("--rerun", default=None, metavar="TARGET",
                   help="live view in Rerun: 'spawn', HOST:PORT of a viewer, or FILE.rrd (needs flynerf[rerun])")
    add_zenoh_args(m)


def mission_config(a, sets: dict, base: dict | None = None, prog: str = "flynerf ground mission") -> MissionConfig:
    """The mission's config from its command line: the preset, ``base`` (a simulated scene's
    place), the command line's place and the ``--set`` values, in that order."""
    kw = dict(drone_id=a.drone, station_id=a.station, seed=a.seed, **(base or {}), **place(a.geofence, a.roi, a.look_at))
    try:
        return preset(a.quality, **kw, **sets)
    except ValueError as e:
        raise SystemExit(f"{prog}: {e}") from None


def run_mission(a, cfg: MissionConfig, extensions=(), prog: str = "flynerf ground mission") -> int:
    """Fly ``cfg`` with the drone over Zenoh (the command line's session), with ``extensions``."""
    from flynerf.shared.signing import SigningKeyError, load_private_key
    from flynerf.shared.zconfig import open_session, settings_from_args

    scorer = Scorer(a.evaluator or default_model_path())
    try:
        key = load_private_key(a.plan_key) if a.plan_key else None
    except SigningKeyError as e:
        raise SystemExit(f"{prog}: {e}") from None
    view = None
    if a.rerun:
        from .liveview import LiveView, LiveViewError  # rerun-sdk is an optional extra

        try:
            view = LiveView(a.rerun, name=f"{a.drone}-{a.out.name}")
        except LiveViewError as e:
            raise SystemExit(f"{prog}: {e}") from None
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with open_session(settings_from_args(a)) as session:
        ing = Ingest(session, a.out / "data", (a.drone,), on_frame=view.frame if view else None).start()
        m = Mission(a.out, cfg, ing, session, scorer, key, say=lambda t: print(t, flush=True), stop=stop, view=view,
                    extensions=tuple(extensions))
        try:
            result = m.run()
        except MissionError as e:
            print(f"{prog}: {e}", flush=True)
            return 1
        finally:
            ing.stop()
            if view is not None:
                view.close()
    if a.json:
        print(json.dumps(result), flush=True)
    else:
        print(f"report: {result['report']}", flush=True)
    return 0


def mission(a) -> int:
    try:
        (sets,) = parse_sets(a.set, MissionConfig)
    except SettingsError as e:
        raise SystemExit(f"flynerf ground mission: {e}") from None
    return run_mission(a, mission_config(a, sets))


def ingest(a) -> int:
    from flynerf.shared.zconfig import open_session, settings_from_args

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


def run(a) -> int:
    from .station import ConfigError, Station, load_config

    try:
        cfg = load_config(a.config)
    except ConfigError as e:
        raise SystemExit(f"flynerf ground run: {e}") from None
    from .liveview import LiveViewError

    st = Station(cfg, say=lambda t: print(t, flush=True))
    signal.signal(signal.SIGTERM, lambda *_: st.stop.set())
    signal.signal(signal.SIGINT, lambda *_: st.stop.set())
    try:
        return st.run(exit_when_done=a.exit_when_done)
    except LiveViewError as e:
        raise SystemExit(f"flynerf ground run: {e}") from None


def main(argv: list[str]) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    a = build_parser().parse_args(argv)
    if a.cmd == "ingest":
        return ingest(a)
    if a.cmd == "mission":
        return mission(a)
    if a.cmd == "run":
        return run(a)
    return 2
