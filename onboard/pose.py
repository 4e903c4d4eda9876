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

# MAVSDK and the Vicon SDK (optional) are imported by the pose sources that use them.

__all__ = ["PoseError", "PoseBuffer", "CameraMount", "body2world_from_ned_quat", "TelemetryPoseSource",
           "MocapPoseSource", "ViconPoseSource", "ned_attitude_from_body2world"]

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

    def newest_s(self) -> float | None:
        """The time of the newest sample (None when empty)."""
        with self._lock:
            return self._t[-1] if self._t else None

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


class ViconPoseSource:
    """Vehicle poses from a Vicon system through its DataStream SDK (``pyvicon-datastream``,
    the optional extra built by ``deploy/build-pyvicon.sh``), on a thread of its own.

    It connects to ``host`` ("HOST" or "HOST:PORT", the SDK's default port 801), streams in
    ServerPush mode with the Z-up axis mapping and takes ``subject``'s ``segment`` (default:
    its root segment) from every new frame: translation (mm -> m) and the global rotation
    matrix, into the world frame by ``mocap2world`` (and on to the autopilot with ``forward``,
    see :class:`MocapPoseSource`). Occluded frames are counted and skipped.

    Latency compensation: a frame arrives ``GetLatencyTotal()`` after its cameras saw it —
    the system's own report of its capture-to-send delay, to which the SDK adds the network's
    share from its pings — plus whatever else is configured (``network_latency_s``), so each
    pose is stamped at ``arrival - total latency``, the moment it describes. ``compensate=False`` stamps arrival (only to measure
    what compensation buys). A lost connection is retried every ``reconnect_s``.
    """

    def __init__(self, host: str, subject: str, segment: str | None = None, buffer: PoseBuffer | None = None,
                 mocap2world: np.ndarray | None = None, forward=None, loop: asyncio.AbstractEventLoop | None = None,
                 network_latency_s: float = 0.0, compensate: bool = True, reconnect_s: float = 1.0):
        self.host = host
        self.subject = subject
        self.segment = segment
        self.mocap = MocapPoseSource(buffer, mocap2world, forward, loop)
        self.buffer = self.mocap.buffer
        self.network_latency_s = network_latency_s
        self.compensate = compensate
        self.reconnect_s = reconnect_s
        self.frames = 0
        self.occluded = 0
        self.connects = 0
        self.last_latency_s = float("nan")
        self.error = ""  #: why no poses are coming, when none are
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="vicon", daemon=True)

    def start(self) -> "ViconPoseSource":
        try:
            import pyvicon_datastream  # noqa: F401
        except ImportError as e:
            raise PoseError(f"the Vicon pose source needs pyvicon-datastream (deploy/build-pyvicon.sh): {e}") from None
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=3)

    def _run(self) -> None:
        import pyvicon_datastream as pv

        while not self._stop.is_set():
            client = pv.PyViconDatastream()
            r = client.connect(self.host)
            if r != pv.Result.Success:
                self.error = f"cannot connect to the Vicon DataStream at {self.host}: {r.name}"
                self._stop.wait(self.reconnect_s)
                continue
            self.connects += 1
            client.enable_segment_data()
            client.set_stream_mode(pv.StreamMode.ServerPush)
            client.set_axis_mapping(pv.Direction.Forward, pv.Direction.Left, pv.Direction.Up)
            last = None
            try:
                while not self._stop.is_set() and client.is_connected():
                    if client.get_frame() != pv.Result.Success:
                        time.sleep(0.001)
                        continue
                    arrival = time.time()
                    n = client.get_frame_number()
                    if n == last:
                        continue
                    last = n
                    names = [client.get_subject_name(i) for i in range(client.get_subject_count())]
                    if self.subject not in names:
                        self.error = f"subject {self.subject!r} is not in the Vicon stream (it has: {', '.join(names) or 'none'})"
                        continue
                    seg = self.segment or client.get_subject_root_segment_name(self.subject)
                    t = client.get_segment_global_translation(self.subject, seg)
                    rot = client.get_segment_global_rotation_matrix(self.subject, seg)
                    if t is None or rot is None:
                        self.occluded += 1
                        continue
                    self.last_latency_s = float(client.get_latency_total()) + self.network_latency_s
                    stamp = arrival - self.last_latency_s if self.compensate else arrival
                    self.mocap.on_pose(stamp, np.asarray(t, float) / 1000.0, np.asarray(rot, float))
                    self.frames += 1
                    self.error = ""
            finally:
                client.disconnect()
            if not self._stop.is_set():
                self.error = f"the Vicon DataStream at {self.host} went away; reconnecting"
                self._stop.wait(self.reconnect_s)
