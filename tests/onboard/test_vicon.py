"""The Vicon pose source through the real DataStream SDK client (pyvicon-datastream) against
the simulated Vicon (sim/vicon.py, the DataStream wire protocol over TCP): poses arrive,
latency is compensated, the mocap frame is turned into the world frame, a missing subject
and a lost server are reported and survived."""

import math
import time

import numpy as np
import pytest

from ..conftest import optional_module  # noqa: E402

optional_module("pyvicon_datastream")

from flynerf.onboard.pose import ViconPoseSource  # noqa: E402
from flynerf.sim.vicon import SimVicon  # noqa: E402

from ..conftest import wait_for  # noqa: E402

T0 = time.time()
SPEED = 2.0  # m/s along x


def truth(t):
    """The vehicle's true pose at time t: flying along x, turning."""
    yaw = 0.5 * (t - T0)
    rot = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1.0]])
    return np.array([SPEED * (t - T0), 1.0, 2.5]), rot


def test_vicon_poses_reach_the_buffer_latency_compensated():
    with SimVicon(lambda: truth(time.time()), subject="drone1", latency_s=0.04, rate_hz=100) as vicon:
        comp = ViconPoseSource(f"127.0.0.1:{vicon.port}", "drone1").start()
        raw = ViconPoseSource(f"127.0.0.1:{vicon.port}", "drone1", compensate=False).start()
        try:
            wait_for(lambda: comp.frames > 60 and raw.frames > 60, 20, "Vicon frames", poll_s=0.05)
            assert comp.last_latency_s == pytest.approx(0.04, abs=0.005)  # the system's 40 ms + the SDK's ping estimate
            now = time.time()
            errs = {"comp": [], "raw": []}
            for t in np.linspace(now - 0.5, now - 0.15, 15):
                p_true, r_true = truth(t)
                for name, src in (("comp", comp), ("raw", raw)):
                    pose = src.buffer.at(t)
                    errs[name].append(np.linalg.norm(pose[:3, 3] - p_true))
                    if name == "comp":
                        assert np.allclose(pose[:3, :3], r_true, atol=0.02)
        finally:
            comp.stop()
            raw.stop()
    # at 2 m/s, 40 ms uncompensated is 8 cm; compensated, what is left is the arrival jitter
    assert np.median(errs["raw"]) > 0.06
    assert np.median(errs["comp"]) < 0.02, errs


def test_mocap_frame_to_world_and_subject_errors():
    world2mocap = np.eye(4)
    world2mocap[:3, :3] = [[0, 1, 0], [-1, 0, 0], [0, 0, 1]]
    world2mocap[:3, 3] = [5.0, -2.0, 0.0]
    p_w, r_w = np.array([1.0, 2.0, 3.0]), np.eye(3)

    def in_mocap():
        return world2mocap[:3, :3] @ p_w + world2mocap[:3, 3], world2mocap[:3, :3] @ r_w

    with SimVicon(in_mocap, subject="drone1", latency_s=0.0) as vicon:
        src = ViconPoseSource(f"127.0.0.1:{vicon.port}", "drone1", mocap2world=np.linalg.inv(world2mocap)).start()
        wrong = ViconPoseSource(f"127.0.0.1:{vicon.port}", "drone7").start()
        try:
            wait_for(lambda: src.frames > 5, 20, "Vicon frames")
            pose = src.buffer.at(time.time() - 0.05)
            assert np.allclose(pose[:3, 3], p_w, atol=1e-6) and np.allclose(pose[:3, :3], r_w, atol=1e-9)
            wait_for(lambda: "drone7" in wrong.error, 10, "the missing subject to be reported")
            assert "it has: drone1" in wrong.error and wrong.frames == 0
        finally:
            src.stop()
            wrong.stop()


def test_server_gone_and_back():
    with SimVicon(lambda: truth(time.time()), subject="drone1") as vicon:
        port = vicon.port
        src = ViconPoseSource(f"127.0.0.1:{port}", "drone1", reconnect_s=0.2).start()
        wait_for(lambda: src.frames > 5, 20, "Vicon frames")
    try:
        wait_for(lambda: src.error, 10, "the lost server to be reported")
        with SimVicon(lambda: truth(time.time()), subject="drone1", port=port):
            n = src.frames
            wait_for(lambda: src.frames > n + 5, 20, "frames after the server came back")
        assert src.connects >= 2
    finally:
        src.stop()
