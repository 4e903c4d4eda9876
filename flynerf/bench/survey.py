"""``flynerf bench survey``: fly a survey in simulation and check what the frames say.

The sim vehicle (MAVLink, in this process's thread), the real MAVSDK, the onboard flight layer
and agent, the telemetry pose source and the simulated camera (the renderer at the vehicle's
true pose). Prints: waypoints reached, frames captured, the largest position error at a
waypoint (true vehicle position vs the waypoint), and how well each frame's *tagged* pose
reproduces it (PSNR of the frame against the renderer at the tagged pose), wall and sim time.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import socket
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

# Each command imports what it runs inside itself (torch, onnxruntime, Zenoh, MAVSDK, the simulator):
# ``--help`` and every other command load none of it.

__all__ = ["main"]


def _udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def run(a, work: Path) -> dict:
    from flynerf.ground.metrics import psnr
    from flynerf.onboard.agent import Agent
    from flynerf.onboard.flight import Flight, FlightConfig
    from flynerf.onboard.pose import TelemetryPoseSource
    from flynerf.onboard.store import CaptureStore
    from flynerf.onboard.stream import FrameStreamer
    from flynerf.shared.codec import decode_jpeg
    from flynerf.shared.geometry import world_from_ned
    from flynerf.shared.messages import Frame, decode
    from flynerf.sim.camera import SimCamera, d435i_intrinsics
    from flynerf.sim.dataset import survey_poses
    from flynerf.sim.vehicle import SimVehicle, config_for_volume
    from flynerf.sim.world import get_scene, render

    scene = get_scene(a.scene)
    poses = survey_poses(scene, a.waypoints)
    lo, hi = scene.flight_volume_array()
    port = _udp_port()
    vcfg = config_for_volume(lo, hi, max_speed_mps=a.speed, pose_noise_m=a.pose_noise)
    intr = d435i_intrinsics(a.downscale)
    cam = SimCamera(scene, intr)
    store = CaptureStore(work / "store")
    streamer = FrameStreamer(store, None, "sim", "survey", status_period_s=0)
    true_err = []
    t0 = time.perf_counter()
    with SimVehicle(port, vcfg) as v:
        def camera(mount):
            rgb, _, t = cam.capture(v.true_body2world() @ mount.cam2body())
            return rgb, t

        fcfg = FlightConfig(address=f"udpin://127.0.0.1:{port}", speed_mps=a.speed, waypoint_timeout_s=120)
        async with Flight(fcfg) as f:
            src = await TelemetryPoseSource(f.telemetry, latency_s=0.0).start()
            agent = Agent(f, src.buffer, camera, intr, streamer)

            orig = agent.capture_here

            async def capture_and_check(pitch):
                ned, _ = v.true_pose_ned()
                true_err.append(float(np.linalg.norm(world_from_ned(ned) - poses[len(true_err)].position_m)))
                await orig(pitch)

            agent.capture_here = capture_and_check
            rep = await agent.fly_and_capture(poses, float(poses[0].position_m[2]), speed_mps=a.speed)
            await src.stop()
        sim_time = v.sim_time_s
    wall = time.perf_counter() - t0
    ps = []
    for seq in store.seqs("survey"):
        fr = decode(store.get("survey", seq), Frame)
        img = decode_jpeg(fr.image).astype(np.float32) / 255
        ps.append(psnr(img, render(scene, fr.cam2world(), fr.intrinsics).rgb))
    return {"waypoints": len(poses), "waypoints_reached": rep.reached, "frames_captured": rep.frames,
            "max_position_error_m": round(max(true_err), 3) if true_err else None,
            "pose_image_psnr_db": round(float(np.min(ps)), 2) if ps else None,
            "pose_image_psnr_db_mean": round(float(np.mean(ps)), 2) if ps else None,
            "wall_s": round(wall, 1), "sim_time_s": round(sim_time, 1), "error": rep.error,
            "scene": a.scene, "image": f"{intr.width}x{intr.height}"}


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="flynerf bench survey", description=__doc__.split("\n\n")[0])
    p.add_argument("--waypoints", type=int, default=40)
    p.add_argument("--scene", default="courtyard")
    p.add_argument("--speed", type=float, default=4.0)
    p.add_argument("--downscale", type=float, default=12.0)
    p.add_argument("--pose-noise", type=float, default=0.0, help="noise on the reported position (m)")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="flynerf-survey-") as tmp:
        out = asyncio.run(run(a, Path(tmp)))
    print(json.dumps(out), flush=True)
    return 0 if out["waypoints_reached"] == out["waypoints"] else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
