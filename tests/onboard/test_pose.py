import asyncio
import math

import numpy as np
import pytest

from flynerf.onboard.pose import CameraMount, PoseBuffer, PoseError, TelemetryPoseSource, body2world_from_ned_quat
from flynerf.shared import geometry as g


def yaw_quat_ned(yaw_deg):
    a = math.radians(yaw_deg) / 2
    return [math.cos(a), 0.0, 0.0, math.sin(a)]  # rotation about NED down


def test_heading_east_is_world_x():
    r = body2world_from_ned_quat(yaw_quat_ned(90))
    assert np.allclose(r[:, 0], [1, 0, 0], atol=1e-9)  # nose east
    assert np.allclose(r[:, 2], [0, 0, 1], atol=1e-9)  # body up is world up
    cam = np.eye(4)
    cam[:3, :3] = r
    c2w = cam @ CameraMount(pitch_deg=-30).cam2body()
    yaw, pitch = g.yaw_pitch_from_cam2world(c2w)
    assert abs(yaw - 90) < 1e-6 and abs(pitch + 30) < 1e-6  # same yaw/pitch convention as plans


def test_buffer_interpolates_and_refuses_gaps():
    b = PoseBuffer(max_gap_s=0.2)
    with pytest.raises(PoseError, match="no pose yet"):
        b.at(0.0)
    b.add(10.0, [0, 0, 0], body2world_from_ned_quat(yaw_quat_ned(0)))
    b.add(10.1, [1, 2, 0], body2world_from_ned_quat(yaw_quat_ned(90)))
    t = b.at(10.05)
    assert np.allclose(t[:3, 3], [0.5, 1, 0])
    yaw, _ = g.yaw_pitch_from_cam2world(t @ CameraMount().cam2body())
    assert abs(yaw - 45) < 1e-6
    with pytest.raises(PoseError, match="no pose within"):
        b.at(11.0)
    b.add(10.05, [0.5, 1.0, 0.0], body2world_from_ned_quat(yaw_quat_ned(45)))  # late sample
    assert len(b) == 3 and np.allclose(b.at(10.05)[:3, 3], [0.5, 1, 0])


def test_telemetry_pose_matches_the_vehicle():
    from flynerf.onboard.flight import Flight, FlightConfig

    from ..onboard.test_flight import udp_port
    from flynerf.sim.vehicle import SimVehicle

    async def main():
        port = udp_port()
        with SimVehicle(port) as v:
            async with Flight(FlightConfig(address=f"udpin://127.0.0.1:{port}")) as f:
                src = await TelemetryPoseSource(f.telemetry, latency_s=0.0).start()
                await f.takeoff(3.0)
                await f.goto([2.0, 1.0, 3.0], 60.0)
                await asyncio.sleep(0.5)
                import time

                pose = src.buffer.at(time.time() - 0.05)
                ned, yaw = v.true_pose_ned()
                assert np.linalg.norm(pose[:3, 3] - g.world_from_ned(ned)) < 0.1
                assert abs(math.degrees(yaw) - 60) < 3
                assert np.allclose(pose[:3, 0], [math.sin(yaw), math.cos(yaw), 0], atol=0.05)
                await src.stop()
                await f.land()

    asyncio.run(asyncio.wait_for(main(), 90))


def test_mocap_poses_reach_the_buffer_and_the_autopilot():
    import time

    from flynerf.onboard.flight import Flight, FlightConfig
    from flynerf.onboard.pose import MocapPoseSource
    from flynerf.sim.mocap import SimMocap
    from flynerf.sim.vehicle import SimVehicle
    from mavsdk.asyncio.plugins.mocap import MocapAsync

    from ..onboard.test_flight import udp_port

    # the mocap room's frame: turned 90 degrees and offset from the world frame
    world2mocap = np.eye(4)
    world2mocap[:3, :3] = [[0, 1, 0], [-1, 0, 0], [0, 0, 1]]
    world2mocap[:3, 3] = [5.0, -2.0, 0.0]

    async def main():
        port = udp_port()
        with SimVehicle(port) as v:
            async with Flight(FlightConfig(address=f"udpin://127.0.0.1:{port}")) as f:
                src = MocapPoseSource(mocap2world=np.linalg.inv(world2mocap), forward=MocapAsync(f.system),
                                      loop=asyncio.get_running_loop())
                with SimMocap(v, src.on_pose, latency_s=0.02, world2mocap=world2mocap):
                    await f.takeoff(2.0)
                    await f.goto([1.5, -1.0, 2.0], 30.0)
                    await asyncio.sleep(0.5)
                    pose = src.buffer.at(time.time() - 0.1)
                    ned, yaw = v.true_pose_ned()
                    assert np.linalg.norm(pose[:3, 3] - g.world_from_ned(ned)) < 0.05
                    assert np.allclose(pose[:3, 0], [math.sin(yaw), math.cos(yaw), 0], atol=0.02)
                    assert src.forwarded > 10 and v.mocap is not None
                    _, est = v.mocap  # what the autopilot received, in NED
                    assert np.linalg.norm(est[:3] - ned) < 0.1 and abs(est[3] - yaw) < 0.05
                await f.land()

    asyncio.run(asyncio.wait_for(main(), 90))
