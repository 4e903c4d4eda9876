"""The agent flying the sim vehicle through MAVSDK, capturing sim-camera frames."""

import asyncio
import time

import numpy as np

from flynerf.ground.metrics import psnr
from flynerf.onboard.agent import Agent
from flynerf.onboard.flight import Flight, FlightConfig
from flynerf.onboard.pose import TelemetryPoseSource
from flynerf.onboard.store import CaptureStore
from flynerf.onboard.stream import FrameStreamer
from flynerf.shared.codec import decode_jpeg
from flynerf.shared.messages import Frame, decode
from flynerf.shared.survey import rectangle_survey
from flynerf.sim.camera import SimCamera, d435i_intrinsics
from flynerf.sim.vehicle import SimVehicle
from flynerf.sim.world import get_scene, render

from .test_flight import udp_port

SCENE = get_scene("pillars")
INTR = d435i_intrinsics(24)  # 80x45


def fly(tmp_path, poses, silence_after=None):
    store = CaptureStore(tmp_path / "store")

    async def main():
        port = udp_port()
        cam = SimCamera(SCENE, INTR)
        with SimVehicle(port) as v:
            def camera(mount):
                rgb, _, t = cam.capture(v.true_body2world() @ mount.cam2body())
                if silence_after is not None and store.count() + 1 >= silence_after:
                    v.silent.set()
                return rgb, t

            async with Flight(FlightConfig(address=f"udpin://127.0.0.1:{port}", link_timeout_s=1.0, speed_mps=4.0)) as f:
                src = await TelemetryPoseSource(f.telemetry, latency_s=0.0).start()
                agent = Agent(f, src.buffer, camera, INTR, FrameStreamer(store, None, "d1", "f1", status_period_s=0))
                rep = await agent.fly_and_capture(poses, poses[0].position_m[2])
                await src.stop()
                return rep, agent.streamer.state

    return store, asyncio.run(asyncio.wait_for(main(), 120))


def test_frames_at_planned_poses_reproduce_their_images(tmp_path):
    poses = rectangle_survey((-7, -9), (7, 7), 7.0, SCENE.look_at, margin_m=2.0, n_poses=4)
    store, (rep, state) = fly(tmp_path, poses)
    assert (rep.reached, rep.frames, rep.error, state) == (4, 4, "", "done")
    for seq, pose in zip(store.seqs("f1"), poses):
        fr = decode(store.get("f1", seq), Frame)
        assert np.linalg.norm(np.array(fr.position_m) - pose.position_m) < 0.35
        img = decode_jpeg(fr.image).astype(np.float32) / 255
        assert psnr(img, render(SCENE, fr.cam2world(), fr.intrinsics).rgb) > 33


def test_silent_vehicle_aborts_and_keeps_stored_frames(tmp_path):
    poses = rectangle_survey((-7, -9), (7, 7), 7.0, SCENE.look_at, margin_m=2.0, n_poses=4)
    store, (rep, state) = fly(tmp_path, poses, silence_after=2)
    assert state == "aborted" and "lost link" in rep.error
    assert rep.frames == 2
    assert CaptureStore(tmp_path / "store").seqs("f1") == [0, 1]  # a restarted agent finds them


def _fly_with_fault(tmp_path, fault: str):
    """Fly 4 poses; at the 2nd capture ``fault`` strikes for real: 'pose' stops the telemetry
    pose source (the frame's pose cannot be found: PoseError), 'camera' makes the camera raise.
    Returns the report, the agent's state and the sim vehicle's modes seen afterwards."""
    poses = rectangle_survey((-7, -9), (7, 7), 7.0, SCENE.look_at, margin_m=2.0, n_poses=4)
    store = CaptureStore(tmp_path / "store")

    async def main():
        port = udp_port()
        cam = SimCamera(SCENE, INTR)
        with SimVehicle(port) as v:
            async with Flight(FlightConfig(address=f"udpin://127.0.0.1:{port}", link_timeout_s=1.0, speed_mps=4.0)) as f:
                src = await TelemetryPoseSource(f.telemetry, latency_s=0.0).start()
                stopped = []

                def camera(mount):
                    if store.count() == 1:
                        if fault == "camera":
                            raise OSError("the camera's USB link went away")
                        if not stopped:  # the pose source dies: no sample near this capture's time
                            stopped.append(asyncio.run_coroutine_threadsafe(src.stop(), loop).result(5))
                            time.sleep(src.buffer.max_gap_s + 0.2)
                    rgb, _, t = cam.capture(v.true_body2world() @ mount.cam2body())
                    return rgb, t

                loop = asyncio.get_running_loop()
                agent = Agent(f, src.buffer, camera, INTR, FrameStreamer(store, None, "d1", "f1", status_period_s=0),
                              pose_wait_s=0.3)
                rep = await agent.fly_and_capture(poses, poses[0].position_m[2])
                modes = {v.s.mode}
                for _ in range(600):  # the vehicle returns and lands on its own (sim time runs in real time)
                    if not v.s.armed:
                        break
                    modes.add(v.s.mode)
                    await asyncio.sleep(0.1)
                await src.stop()
                return rep, agent.streamer.state, modes, v.s.armed

    return asyncio.run(asyncio.wait_for(main(), 150))


def test_a_pose_or_camera_error_mid_plan_returns_the_vehicle_and_lands_it(tmp_path):
    """Once a PoseError (or a camera error) escaped the flight with no return commanded: now any
    error ends in return to launch, confirmed, and the vehicle lands and disarms."""
    for fault, words in (("pose", "pose"), ("camera", "OSError: the camera's USB link went away")):
        rep, state, modes, armed = _fly_with_fault(tmp_path / fault, fault)
        assert rep.frames == 1 and modes & {"RTL", "LAND"} and not armed, (fault, modes, armed)  # it came down
        assert state == "aborted" and words in rep.error, rep.error
        assert "(vehicle: RETURN_TO_LAUNCH)" in rep.error or "(vehicle: LAND)" in rep.error, rep.error  # confirmed
