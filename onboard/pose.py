"""Pose sources: where the camera was when a frame was taken.

A pose source fills a :class:`PoseBuffer` with timestamped vehicle poses in the world frame
(ENU); a frame's camera pose is the buffer interpolated at the frame's capture time (linear
in position, slerp in rotation) composed with the camera's mount on the vehicle. Each source
has a ``latency_s``: how much older a sample is than the moment it arrives (telemetry over
MAVLink, a motion-capture network), subtracted from its arrival time.

Frames used here:
* vehicle body: FLU (x forward, y left, z up) in the world frame; the autopilot reports FRD
  in NED, converted in :func:`body2world_from_ned_quat`;
* camera: OpenCV, mounted looking along body +x, tilted by ``pitch_deg`` (negative = down).
"""

from __future__ import annotations

import asyncio
import bisect
import logging
import threading
import time
from dataclasses import dataclass

import numpy as np

from flynerf.shared import geometry

__all__ = ["PoseError", "PoseBuffer", "CameraMount", "body2world_from_ned_quat", "TelemetryPoseSource",
           "MocapPoseSource", "ned_attitude_from_body2world"]

_FRD2FLU = np.diag([1.0, -1.0, -1.0])


class PoseError(LookupError):
    """No pose can be given for that time (none yet, too old, or too far from any sample)."""


def body2world_from_ned_quat(q_wxyz) -> np.ndarray:
    """Body (FLU) -> world (ENU) rotation from an autopilot attitude quaternion (FRD -> NED)."""
    r_ned_frd = geometry.matrix_from_quat(q_wxyz)
    return geometry.NED2WORLD @ r_ned_frd @ _FRD2FLU


@dataclass(frozen=True)
class CameraMount:
    """The camera on the vehicle: offset (body FLU metres) and tilt below/above the nose."""

    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pitch_deg: float = 0.0

    def cam2body(self) -> np.ndarray:
        p = np.radians(self.pitch_deg)
        fwd = np.array([np.cos(p), 0.0, np.sin(p)])  # body frame
        right = np.array([0.0, -1.0, 0.0])
        down = np.cross(fwd, right)
        t = np.eye(4)
        t[:3, 0], t[:3, 1], t[:3, 2], t[:3, 3] = right, down, fwd, self.offset_m
        return t


class PoseBuffer:
    """Time-ordered vehicle poses (thread-safe); ``at(t)`` interpolates."""

    def __init__(self, horizon_s: float = 30.0, max_gap_s: float = 0.5):
        self.horizon_s = horizon_s
        self.max_gap_s = max_gap_s
        self._t: list[float] = []
        self._p: list[np.ndarray] = []
        self._q: list[np.ndarray] = []
        self._lock = threading.Lock()

    def add(self, t_s: float, position_m, body2world: np.ndarray) -> None:
        q = geometry.quat_from_matrix(body2world)
        with self._lock:
            if self._t and t_s < self._t[-1]:
                i = bisect.bisect(self._t, t_s)  # late sample: keep the order
            else:
                i = len(self._t)
            if self._q and i > 0 and np.dot(self._q[i - 1], q) < 0:
                q = -q
            self._t.insert(i, t_s)
            self._p.insert(i, np.asarray(position_m, dtype=float))
            self._q.insert(i, q)
            while self._t and self._t[-1] - self._t[0] > self.horizon_s:
                self._t.pop(0)
                self._p.pop(0)
                self._q.pop(0)

    def __len__(self) -> int:
        return len(self._t)

    def at(self, t_s: float) -> np.ndarray:
        """Body-to-world 4x4 at ``t_s``; PoseError if no sample lies within ``max_gap_s``."""
        with self._lock:
            if not self._t:
                raise PoseError("no pose yet")
            i = bisect.bisect(self._t, t_s)
            before = self._t[i - 1] if i > 0 else None
            after = self._t[i] if i < len(self._t) else None
            if (before is None or t_s - before > self.max_gap_s) and (after is None or after - t_s > self.max_gap_s):
                near = min(abs(t_s - x) for x in self._t)
                raise PoseError(f"no pose within {self.max_gap_s} s of t={t_s:.3f} (nearest {near:.3f} s away)")
            if before is not None and after is not None and (after - before) > 2 * self.max_gap_s:
                raise PoseError(f"pose samples around t={t_s:.3f} are {after - before:.3f} s apart")
            lo, hi = max(i - 1, 0), min(i + 1, len(self._t))
            p, q = geometry.interpolate_pose(self._t[lo:hi], self._p[lo:hi], self._q[lo:hi], t_s)
        return geometry.pose_matrix(p, q)

    def camera_at(self, t_s: float, mount: CameraMount) -> np.ndarray:
        """OpenCV camera-to-world at ``t_s``."""
        return self.at(t_s) @ mount.cam2body()


class TelemetryPoseSource:
    """Vehicle poses from the autopilot's telemetry (MAVSDK odometry-like streams), for
    outdoor flight: position from POSITION_VELOCITY_NED, attitude from ATTITUDE_QUATERNION."""

    def __init__(self, telemetry, buffer: PoseBuffer | None = None, latency_s: float = 0.02):
        self.telemetry = telemetry
        self.buffer = buffer or PoseBuffer()
        self.latency_s = latency_s
        self._q: np.ndarray | None = None
        self._tasks: list[asyncio.Task] = []

    async def start(self) -> "TelemetryPoseSource":
        self._tasks = [asyncio.create_task(self._attitude()), asyncio.create_task(self._position())]
        return self

    async def stop(self) -> None:
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            try:
                await t
            except (asyncio.CancelledError, Exception):
                pass

    async def _attitude(self) -> None:
        async for q in self.telemetry.subscribe_attitude_quaternion():
            self._q = np.array([q.w, q.x, q.y, q.z])

    async def _position(self) -> None:
        async for pv in self.telemetry.subscribe_position_velocity_ned():
            if self._q is None:
                continue
            p = pv.position
            t = time.time() - self.latency_s
            self.buffer.add(t, geometry.world_from_ned([p.north_m, p.east_m, p.down_m]),
                            body2world_from_ned_quat(self._q))


def ned_attitude_from_body2world(body2world: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians of an FRD body in NED, from a FLU body-to-world rotation."""
    r = geometry.NED2WORLD @ np.asarray(body2world, dtype=float)[:3, :3] @ _FRD2FLU  # NED <- FRD
    yaw = float(np.arctan2(r[1, 0], r[0, 0]))
    pitch = float(-np.arcsin(np.clip(r[2, 0], -1.0, 1.0)))
    roll = float(np.arctan2(r[2, 1], r[2, 2]))
    return roll, pitch, yaw


class MocapPoseSource:
    """Vehicle poses from a motion-capture system (the paper's Vicon), for indoor flight.

    ``on_pose(t_capture_s, position_m, body2world)`` is what a mocap client calls for every
    tracked frame, already stamped with the capture time (the DataStream SDK gives latency):
    poses are given in the mocap frame and turned into the world frame by ``mocap2world``.
    With ``forward`` (a MAVSDK ``MocapAsync``), each pose is also sent to the autopilot as a
    VISION_POSITION_ESTIMATE, as an indoor PX4 needs for its own estimator.
    """

    def __init__(self, buffer: PoseBuffer | None = None, mocap2world: np.ndarray | None = None,
                 forward=None, loop: asyncio.AbstractEventLoop | None = None):
        self.buffer = buffer or PoseBuffer()
        self.mocap2world = np.eye(4) if mocap2world is None else np.asarray(mocap2world, dtype=float)
        self.forward = forward
        self.loop = loop
        self.forwarded = 0

    def on_pose(self, t_capture_s: float, position_m, body2world_mocap: np.ndarray) -> None:
        t = self.mocap2world
        pos = t[:3, :3] @ np.asarray(position_m, dtype=float) + t[:3, 3]
        rot = t[:3, :3] @ np.asarray(body2world_mocap, dtype=float)[:3, :3]
        self.buffer.add(t_capture_s, pos, rot)
        if self.forward is not None and self.loop is not None:
            self.loop.call_soon_threadsafe(lambda: asyncio.ensure_future(self._send(t_capture_s, pos, rot)))

    async def _send(self, t_s: float, pos: np.ndarray, rot: np.ndarray) -> None:
        from mavsdk.asyncio.plugins.mocap import AngleBody, Covariance, PositionBody, VisionPositionEstimate

        n, e, d = geometry.ned_from_world(pos)
        roll, pitch, yaw = ned_attitude_from_body2world(rot)
        msg = VisionPositionEstimate(int(t_s * 1e6), PositionBody(float(n), float(e), float(d)),
                                     AngleBody(roll, pitch, yaw), Covariance([float("nan")]))
        try:
            await self.forward.set_vision_position_estimate(msg)
            self.forwarded += 1
        except Exception as e:  # fire and forget, as MAVLink mocap is; count what went out
            logging.getLogger(__name__).warning("mocap forward failed: %s", e)
