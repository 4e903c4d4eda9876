"""``flynerf sim ...``: the simulated world."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from flynerf.shared.cliargs import floats, int_range

# Each command imports what it runs inside itself (torch, onnxruntime, Zenoh, MAVSDK, the simulator):
# ``--help`` and every other command load none of it.

__all__ = ["main"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="flynerf sim", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("scenes", help="list the scenes and their train/test split")
    s.add_argument("--json", action="store_true")
    d = sub.add_parser("dataset", help="render a dataset of a scene (nerfstudio, Blender or instant-ngp format)")
    d.add_argument("scene")
    d.add_argument("--poses", default="survey", help="survey, sphere, or a JSON file of poses")
    d.add_argument("--n", type=int_range(2, 10000), default=None,
                   help="number of poses (survey / sphere: 40; blender: training views, 100; instant-ngp: 60)")
    d.add_argument("--out", type=Path, required=True)
    d.add_argument("--downscale", type=float, default=6.0, help="divide the 1920x1080 camera by this")
    d.add_argument("--seed", type=int, default=0, help="scene seed")
    d.add_argument("--depth", action="store_true", help="also write 16-bit depth PNGs")
    d.add_argument("--format", choices=["nerfstudio", "blender", "instant-ngp"], default="nerfstudio",
                   help="blender: RGBA object views on a sphere (object scenes such as 'totem'); "
                        "instant-ngp: a handheld phone walk around the scene (see flynerf.sim.phone)")
    d.add_argument("--size", type=int_range(8, 4096), default=None,
                   help="image side (blender: 100) or width (instant-ngp, 4:3: 240)")
    d.add_argument("--n-test", type=int, default=200, help="test views (blender format)")
    d.add_argument("--supersample", type=int_range(1, 16), default=None,
                   help="blender / instant-ngp: each pixel the mean of N x N sub-pixel samples (4 / 2)")
    d.add_argument("--radius", type=float, default=None,
                   help="instant-ngp: radius of the walk (m; default: monument 7.5, courtyard 11, else outside the bounds)")
    d.add_argument("--pose-noise", type=float, default=0.0,
                   help="nerfstudio / instant-ngp: error of the written positions (m of the world, per axis)")
    d.add_argument("--pose-noise-deg", type=float, default=0.0,
                   help="nerfstudio / instant-ngp: error of the written orientations (degrees, per axis)")
    d.add_argument("--exact-every", type=int_range(0, 10000), default=0,
                   help="with pose noise, every N-th frame keeps its true pose (8: the frames the NeRF commands "
                        "hold out by default; 0: none)")
    v = sub.add_parser("vehicle", help="run a simulated PX4-like vehicle for MAVSDK (udpin on PORT)")
    v.add_argument("--port", type=int, default=14540, help="the UDP port MAVSDK listens on (udpin://127.0.0.1:PORT)")
    v.add_argument("--host", default="127.0.0.1")
    v.add_argument("--sysid", type=int, default=1)
    v.add_argument("--seconds", type=float, default=0.0, help="stop after S seconds (0 = until SIGTERM)")
    v.add_argument("--scene", default=None, help="take the geofence from this scene's flight volume")
    v.add_argument("--truth-port", type=int, default=None,
                   help="answer true-pose requests on this UDP port (for a sim camera in another process)")
    v.add_argument("--max-speed", type=float, default=5.0)
    v.add_argument("--battery-s", type=float, default=1200.0, help="hover time on a full battery, s")
    v.add_argument("--battery-s-per-m", type=float, default=0.2, help="each metre flown costs this many seconds of hover")
    v.add_argument("--battery-start", type=float, default=100.0, help="the charge at power-on, percent")
    v.add_argument("--pose-noise", type=float, default=0.0, help="noise on the reported position (m)")
    v.add_argument("--seed", type=int, default=0)
    v.add_argument("--start", type=floats(2), default=(0.0, 0.0), help="x,y (world, m) where it stands at power-on")
    m = sub.add_parser("vicon", help="a simulated Vicon system (DataStream protocol over TCP) tracking a sim vehicle")
    m.add_argument("--truth", required=True, help="HOST:PORT of the sim vehicle's truth channel (its --truth-port)")
    m.add_argument("--port", type=int, default=801, help="TCP port of the DataStream server (Vicon's own: 801)")
    m.add_argument("--host", default="127.0.0.1")
    m.add_argument("--subject", default="drone1")
    m.add_argument("--rate", type=float, default=100.0, help="frames per second")
    m.add_argument("--latency", type=float, default=0.01, help="seconds from capture to send (reported per frame)")
    m.add_argument("--noise", type=float, default=0.0, help="position noise (m)")
    m.add_argument("--mocap-to-world", type=floats(4), default=(0.0, 0.0, 0.0, 0.0), metavar="X,Y,Z,YAW_DEG",
                   help="where the mocap frame's origin lies in the world, and its turn about up")
    m.add_argument("--seed", type=int, default=0)
    r = sub.add_parser("picture", help="render one overview picture of a scene to a PNG")
    r.add_argument("scene")
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--size", default="640x360")
    return p


def main(argv: list[str]) -> int:
    a = build_parser().parse_args(argv)
    from .world import SPLITS, get_scene

    if a.cmd == "scenes":
        if a.json:
            print(json.dumps(SPLITS))
        else:
            for split, names in SPLITS.items():
                for n in names:
                    print(f"{split:5}  {n:12}  {get_scene(n).description}")
        return 0
    if a.cmd == "dataset":
        from .dataset import poses_for, render_dataset

        scene = get_scene(a.scene, a.seed)
        progress = lambda i, n: print(f"\rrendered {i}/{n}", end="", file=sys.stderr)  # noqa: E731
        if a.format == "blender" and (a.pose_noise or a.pose_noise_deg):
            print("flynerf sim dataset: --pose-noise and --pose-noise-deg are for the nerfstudio and instant-ngp "
                  "formats (a Blender dataset's poses are exact)", file=sys.stderr)
            return 2
        if a.format == "blender":
            from .blender import render_blender_dataset

            path = render_blender_dataset(scene, a.out, a.size or 100, n_train=a.n or 100, n_test=a.n_test, seed=a.seed,
                                          supersample=a.supersample or 4, progress=progress)
        elif a.format == "instant-ngp":
            from .phone import render_phone_dataset

            try:
                path = render_phone_dataset(scene, a.out, a.n or 60, a.size or 240, a.radius,
                                            supersample=a.supersample or 2, pose_noise_m=a.pose_noise,
                                            pose_noise_deg=a.pose_noise_deg, exact_every=a.exact_every,
                                            seed=a.seed, progress=progress)
            except ValueError as e:
                print(f"flynerf sim dataset: {e}", file=sys.stderr)
                return 2
        else:
            path = render_dataset(scene, poses_for(scene, a.poses, a.n or 40), a.out, downscale=a.downscale,
                                  depth=a.depth, progress=progress, pose_noise_m=a.pose_noise,
                                  pose_noise_deg=a.pose_noise_deg, exact_every=a.exact_every, seed=a.seed)
        print(f"\n{path}")
        return 0
    if a.cmd == "vehicle":
        import signal
        import threading

        from .vehicle import SimVehicle, VehicleConfig, config_for_volume

        stop = threading.Event()
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        signal.signal(signal.SIGINT, lambda *_: stop.set())
        kw = dict(sysid=a.sysid, max_speed_mps=a.max_speed, battery_s=a.battery_s, battery_s_per_m=a.battery_s_per_m,
                  battery_start=a.battery_start / 100.0, pose_noise_m=a.pose_noise,
                  seed=a.seed, start_ned=(a.start[1], a.start[0], 0.0))
        if a.scene:
            lo, hi = get_scene(a.scene).flight_volume_array()
            cfg = config_for_volume(lo, hi, **kw)
        else:
            cfg = VehicleConfig(**kw)
        with SimVehicle(a.port, cfg, a.host) as v:
            truth = f", truth on udp {a.host}:{v.serve_truth(a.truth_port, a.host)}" if a.truth_port is not None else ""
            print(f"sim vehicle {a.sysid} sending to udp {a.host}:{a.port}{truth}", flush=True)
            stop.wait(a.seconds or None)
        return 0
    if a.cmd == "vicon":
        import signal
        import threading

        import numpy as np

        from flynerf.shared import geometry

        from .truth import TruthClient
        from .vicon import SimVicon

        stop = threading.Event()
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        signal.signal(signal.SIGINT, lambda *_: stop.set())
        truth = TruthClient.parse(a.truth)
        m2w = geometry.frame_to_world(*a.mocap_to_world)
        w2m = np.linalg.inv(m2w)

        def pose():
            b2w = truth.body2world()
            return w2m[:3, :3] @ b2w[:3, 3] + w2m[:3, 3], w2m[:3, :3] @ b2w[:3, :3]

        with SimVicon(pose, a.subject, a.port, a.rate, a.latency, a.noise, a.seed, a.host) as v:
            print(f"sim vicon: subject {a.subject} on tcp {a.host}:{v.port}", flush=True)
            stop.wait()
        return 0
    if a.cmd == "picture":
        import numpy as np
        from PIL import Image

        from flynerf.shared import geometry
        from flynerf.shared.messages import Intrinsics

        from .world import render

        w, h = (int(x) for x in a.size.split("x"))
        scene = get_scene(a.scene)
        lo, hi = scene.bounds_array()
        eye = [hi[0] + 5, lo[1] - 3, hi[2] + 3]
        out = render(scene, geometry.look_at_cam2world(eye, scene.look_at), Intrinsics(w, h, 0.6 * w, 0.6 * w, w / 2, h / 2))
        a.out.parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray((out.rgb * 255 + 0.5).astype(np.uint8)).save(a.out)
        print(a.out)
        return 0
    return 2
