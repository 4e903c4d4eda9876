"""``flynerf onboard ...``: the drone's commands (light: no torch, nothing from ground/)."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time
from pathlib import Path

from flynerf.shared.cliargs import floats, image_size
from flynerf.shared.states import DroneState

# Each command imports what it runs inside itself (torch, onnxruntime, Zenoh, MAVSDK, the simulator):
# ``--help`` and every other command load none of it.

__all__ = ["main"]

log = logging.getLogger("flynerf.onboard")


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

    g = sub.add_parser("agent", help="the long-running agent: fly a survey, then capture plans from the ground")
    g.add_argument("--drone", default="drone1", help="drone id")
    g.add_argument("--store", type=Path, required=True, help="capture store folder (survives restarts)")
    g.add_argument("--quota-mb", type=float, default=None)
    g.add_argument("--mavsdk", default="udpin://0.0.0.0:14540", help="MAVSDK connection URL of the autopilot")
    g.add_argument("--camera", default="sim",
                   help="'sim' (needs --sim-scene and --sim-truth), 'realsense' (the D435i) or 'realsense:FILE' "
                        "(a .db3/.bag recording, played in real time)")
    g.add_argument("--rs-size", type=image_size, default=(1280, 720), help="RealSense colour size WxH")
    g.add_argument("--rs-fps", type=int, default=30, help="RealSense stream rate")
    g.add_argument("--rs-serial", default=None, help="RealSense serial number (default: the first camera)")
    g.add_argument("--rs-depth", action="store_true", help="also send depth aligned to colour")
    g.add_argument("--sim-scene", default=None, help="scene the simulated camera renders")
    g.add_argument("--sim-truth", default=None, help="HOST:PORT of the sim vehicle's truth channel")
    g.add_argument("--downscale", type=float, default=12.0, help="sim camera: D435i resolution / this")
    g.add_argument("--pose-source", default="telemetry",
                   help="'telemetry' (the autopilot's estimate, outdoors) or 'vicon:HOST[:PORT]' (a Vicon "
                        "DataStream, indoors; its poses are also sent to the autopilot as vision estimates)")
    g.add_argument("--vicon-subject", default=None, help="the Vicon subject of this drone (default: the drone id)")
    g.add_argument("--vicon-segment", default=None, help="its segment (default: the subject's root)")
    g.add_argument("--mocap-to-world", type=floats(4), default=(0.0, 0.0, 0.0, 0.0), metavar="X,Y,Z,YAW_DEG",
                   help="where the mocap frame's origin lies in the world frame, and its turn about up")
    g.add_argument("--vicon-network-latency", type=float, default=0.0,
                   help="seconds added to the latency the Vicon SDK reports (which has its own ping estimate)")
    g.add_argument("--survey", type=Path, default=None, help="poses JSON of the survey flown at start")
    g.add_argument("--survey-flight", default="survey", help="flight id of the survey")
    g.add_argument("--survey-speed", type=float, default=3.0)
    g.add_argument("--still", type=float, default=None, metavar="MPS",
                   help="a waypoint is reached only once the vehicle is also slower than this (a photo in a hover)")
    g.add_argument("--station", default="ground1", help="the ground station whose plans are flown")
    g.add_argument("--trust", type=Path, action="append", default=[], metavar="STATION.pub",
                   help="the ground station's public key (repeatable while a key is rotated): plans it did not sign "
                        "are refused")
    g.add_argument("--insecure-unsigned-plans", action="store_true",
                   help="start without --trust and fly unsigned plans from anyone on the network (development only)")
    g.add_argument("--geofence", type=floats(6), default=None, help="x0,y0,z0,x1,y1,z1 world box plans must stay in")
    g.add_argument("--keep-out", type=floats(6), action="append", default=[], metavar="x0,y0,z0,x1,y1,z1",
                   help="a world box no plan may enter (repeatable): a plan with a pose or a leg in it is refused")
    g.add_argument("--min-alt", type=float, default=1.0)
    g.add_argument("--max-plan-poses", type=int, default=200)
    g.add_argument("--max-speed", type=float, default=5.0)
    g.add_argument("--battery-full-s", type=float, default=1200.0, help="hover time on a full battery, s")
    g.add_argument("--battery-s-per-m", type=float, default=0.2, help="each metre flown costs this many seconds of hover")
    g.add_argument("--battery-reserve-pct", type=float, default=25.0,
                   help="charge kept to return and land: a plan must fit in what is above it")
    g.add_argument("--no-battery-check", action="store_true", help="fly plans whatever they cost of the battery")
    g.add_argument("--hold-for-plan", type=float, default=0.0, metavar="S",
                   help="after the survey, hover where it ended up to S s for a plan, then return and land "
                        "(a plan refused or the battery reserve ends the wait sooner); 0: land after the survey")
    g.add_argument("--exit-after-plans", type=int, default=0, help="stop after N flown plans (0 = never)")
    g.add_argument("--jpeg-quality", type=int, default=90)
    add_zenoh_args(g)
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
        streamer.state = DroneState.STREAMING
        n = 0
        try:
            for img in iterate(source):
                if stop.is_set():
                    break
                streamer.capture(img)
                n += 1
        except StoreFullError as e:
            streamer.state, streamer.message = DroneState.STORE_FULL, str(e)
            print(f"flynerf onboard: capture stopped: {e}", file=sys.stderr)
        if streamer.state == DroneState.STREAMING:
            streamer.state = DroneState.DONE
        streamer.publish_status()
        print(f"captured {n} frames, published {streamer.published}, stored {store.count(a.flight)}", flush=True)
        stop.wait(a.linger)
        streamer.close()
        link.close()
    return 1 if streamer.state == DroneState.STORE_FULL else 0


def _sim_camera(a):
    """The simulated camera: the world renderer at the sim vehicle's true pose."""
    if not (a.sim_scene and a.sim_truth):
        raise SystemExit("flynerf onboard agent: --camera sim needs --sim-scene and --sim-truth")
    from flynerf.sim.camera import SimCamera, d435i_intrinsics
    from flynerf.sim.truth import TruthClient
    from flynerf.sim.world import get_scene

    intr = d435i_intrinsics(a.downscale)
    cam = SimCamera(get_scene(a.sim_scene), intr)
    truth = TruthClient.parse(a.sim_truth)

    def capture(mount):
        rgb, _, t = cam.capture(truth.body2world() @ mount.cam2body())
        return rgb, t

    return capture, intr


def _realsense_camera(a):
    """The RealSense: each trigger takes the first frame exposed after it."""
    from .camera.realsense import CameraError, RealSenseCamera

    path = a.camera.removeprefix("realsense").removeprefix(":") or None
    try:
        cam = RealSenseCamera(a.rs_size[0], a.rs_size[1], a.rs_fps, depth=a.rs_depth, serial=a.rs_serial, playback=path)
    except CameraError as e:
        raise SystemExit(f"flynerf onboard agent: {e}") from None

    def capture(mount):
        img = cam.capture_after(time.time())
        return img.rgb, img.t_capture_s, img.depth_m

    return capture, cam.intrinsics


async def _pose_source(a, flight):
    """The telemetry pose source, or a Vicon one that also feeds the autopilot."""
    import asyncio

    from flynerf.shared import geometry

    from .pose import PoseError, TelemetryPoseSource, ViconPoseSource

    if a.pose_source == "telemetry":
        return await TelemetryPoseSource(flight.telemetry, latency_s=0.0).start()
    if not a.pose_source.startswith("vicon:") or not a.pose_source.removeprefix("vicon:"):
        raise SystemExit(f"flynerf onboard agent: --pose-source must be telemetry or vicon:HOST[:PORT], got {a.pose_source!r}")
    from mavsdk.asyncio.plugins.mocap import MocapAsync

    m2w = geometry.frame_to_world(*a.mocap_to_world)
    try:
        return ViconPoseSource(a.pose_source.removeprefix("vicon:"), a.vicon_subject or a.drone, a.vicon_segment,
                               mocap2world=m2w, forward=MocapAsync(flight.system), loop=asyncio.get_running_loop(),
                               network_latency_s=a.vicon_network_latency).start()
    except PoseError as e:
        raise SystemExit(f"flynerf onboard agent: {e}") from None


async def _agent(a, stop_flag: threading.Event) -> int:
    import asyncio

    from flynerf.shared.energy import EnergyModel
    from flynerf.shared.signing import SigningKeyError, load_public_key
    from flynerf.shared.survey import load_poses
    from flynerf.shared.zconfig import open_session, settings_from_args

    from .flight import Flight, FlightConfig, FlightError
    from .link import DroneLink
    from .plans import PlanGate, PlanPolicy
    from .service import AgentService, ServiceConfig
    from .store import CaptureStore
    from .stream import FrameStreamer

    if not a.trust and not a.insecure_unsigned_plans:
        raise SystemExit("flynerf onboard agent: no --trust STATION.pub: the agent flies only plans its ground station "
                         "signed ('flynerf keys new' on the station makes the pair); --insecure-unsigned-plans for "
                         "development only")
    try:
        trusted = tuple(load_public_key(p) for p in a.trust)
    except SigningKeyError as e:
        raise SystemExit(f"flynerf onboard agent: {e}") from None
    if not trusted:
        log.critical("INSECURE: --insecure-unsigned-plans: this drone flies unsigned plans from anyone on its network")
    if not (0 <= a.hold_for_plan < float("inf")):
        raise SystemExit(f"flynerf onboard agent: --hold-for-plan must be seconds >= 0, got {a.hold_for_plan}")
    if a.still is not None and not a.still > 0:
        raise SystemExit(f"flynerf onboard agent: --still must be a speed above 0 m/s, got {a.still}")
    if a.camera == "sim":
        camera, intr = _sim_camera(a)
    elif a.camera == "realsense" or a.camera.startswith("realsense:"):
        camera, intr = _realsense_camera(a)
    else:
        raise SystemExit(f"flynerf onboard agent: unknown --camera {a.camera!r} (sim, realsense or realsense:FILE)")
    survey = load_poses(a.survey) if a.survey else None
    try:
        policy = PlanPolicy(station_id=a.station, trusted=trusted,
                            max_poses=a.max_plan_poses, max_speed_mps=a.max_speed, min_alt_m=a.min_alt,
                            keep_out=tuple((tuple(b[:3]), tuple(b[3:])) for b in a.keep_out),
                            energy=None if a.no_battery_check else EnergyModel(a.battery_full_s, a.battery_s_per_m,
                                                                               a.battery_reserve_pct),
                            **({"geofence_lo": a.geofence[:3], "geofence_hi": a.geofence[3:]} if a.geofence else {}))
    except ValueError as e:
        raise SystemExit(f"flynerf onboard agent: {e}") from None
    quota = None if a.quota_mb is None else int(a.quota_mb * 1e6)
    store = CaptureStore(a.store, quota_bytes=quota)
    gate = PlanGate(policy, state_path=Path(a.store) / "plan_state.json")
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    threading.Thread(target=lambda: (stop_flag.wait(), loop.call_soon_threadsafe(stop.set)), daemon=True).start()
    with open_session(settings_from_args(a)) as session:
        link = DroneLink(session, a.drone, store)
        streamer = FrameStreamer(store, link, a.drone, a.survey_flight, a.jpeg_quality)
        try:
            async with Flight(FlightConfig(address=a.mavsdk, waypoint_timeout_s=120, still_mps=a.still)) as f:
                src = await _pose_source(a, f)
                svc = AgentService(ServiceConfig(a.drone, a.survey_flight, survey_speed_mps=a.survey_speed,
                                                 exit_after_plans=a.exit_after_plans, hold_for_plan_s=a.hold_for_plan),
                                   f, src.buffer, camera, intr, link, streamer, gate, survey,
                                   pose_source_name="mocap" if a.pose_source.startswith("vicon:") else "telemetry")
                await svc.run(stop)
                if asyncio.iscoroutinefunction(src.stop):
                    await src.stop()
                else:
                    src.stop()
        except FlightError as e:
            streamer.state, streamer.message = DroneState.ABORTED, str(e)
            streamer.publish_status()
            print(f"flynerf onboard agent: {e}", file=sys.stderr)
        state = streamer.state
        await asyncio.sleep(0.5)  # let the last status and frames leave
        streamer.close()
        link.close()
    return 1 if state == DroneState.ABORTED else 0


def agent(a) -> int:
    import asyncio

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    return asyncio.run(_agent(a, stop))


def main(argv: list[str]) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    a = build_parser().parse_args(argv)
    if a.cmd == "stream":
        return stream(a)
    if a.cmd == "agent":
        return agent(a)
    return 2
