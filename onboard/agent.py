"""The onboard agent: flies capture poses and turns what the camera sees there into frames.

States (published as :class:`Status` through the streamer): ``idle`` -> ``survey`` (or
``capturing`` for a plan) -> ``landing`` -> ``done``; a failure goes to ``aborted`` with the
reason. At each reached pose the camera is triggered; the frame is tagged with the pose the
agent *measured* (its pose source interpolated at the capture time, composed with the camera
mount at the pose's gimbal pitch), stored, then published.

The camera is any callable ``capture(mount) -> (rgb, t_capture_s[, depth_m])``: a real camera
(the RealSense: the first frame exposed after the trigger, depth aligned to it) ignores the
mount (the gimbal is set by the flight controller); in simulation it renders the world at the
vehicle's *true* pose, so pose noise shows up as it would on a real drone.

The long-running service around it (survey, plans from the plan key, watchdog, restart
recovery) is :mod:`.service`.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from flynerf.shared.messages import CapturePose, Intrinsics
from flynerf.shared.states import DroneState

from .camera.base import CapturedImage
from .flight import Flight, FlightError
from .pose import CameraMount, PoseBuffer, PoseError
from .store import StoreFullError
from .stream import FrameStreamer

__all__ = ["Agent", "CaptureReport"]

log = logging.getLogger(__name__)

CameraFn = Callable[[CameraMount], tuple[np.ndarray, float]]


@dataclass
class CaptureReport:
    waypoints: int = 0
    reached: int = 0
    frames: int = 0
    position_errors_m: list = field(default_factory=list)
    error: str = ""


class Agent:
    def __init__(self, flight: Flight, poses: PoseBuffer, camera: CameraFn, intrinsics: Intrinsics,
                 streamer: FrameStreamer, mount_offset_m=(0.0, 0.0, 0.0), pose_source_name: str = "telemetry",
                 pose_wait_s: float = 2.0):
        self.flight = flight
        self.poses = poses
        self.camera = camera
        self.intrinsics = intrinsics
        self.streamer = streamer
        self.mount_offset_m = tuple(mount_offset_m)
        self.pose_source_name = pose_source_name
        self.pose_wait_s = pose_wait_s

    def _state(self, state: str, message: str = "") -> None:
        if state != self.streamer.state or message != self.streamer.message:
            log.info("state %s%s", state, f": {message}" if message else "")
        self.streamer.state, self.streamer.message = state, message
        self.streamer.publish_status()

    async def capture_here(self, pitch_deg: float) -> None:
        """Trigger the camera (on a worker thread: telemetry and setpoints go on meanwhile),
        then tag the frame with the pose at its capture time. Pose samples arrive late (the
        link's latency, a busy CPU), so the tag waits up to ``pose_wait_s`` for a sample at or
        after the capture time before interpolating; without one it is a PoseError."""
        mount = CameraMount(self.mount_offset_m, pitch_deg)
        rgb, t, *depth = await asyncio.to_thread(self.camera, mount)
        deadline = time.monotonic() + self.pose_wait_s
        while (self.poses.newest_s() or -math.inf) < t and time.monotonic() < deadline:
            await asyncio.sleep(0.01)  # (an empty buffer waits too, then says "no pose yet")
        c2w = self.poses.camera_at(t, mount)
        self.streamer.capture(CapturedImage(t, self.intrinsics, rgb=rgb, depth_m=depth[0] if depth else None), cam2world=c2w,
                              pose_source=self.pose_source_name)

    async def fly_and_capture(self, poses: list[CapturePose], alt_m: float, state: DroneState = DroneState.SURVEY,
                              speed_mps: float | None = None, takeoff: bool = True, land: bool = True) -> CaptureReport:
        """Take off, fly ``poses`` capturing at each, land (``takeoff`` False: it is in the air
        already; ``land`` False: hold where the last pose is). Errors abort (return home) and
        are reported, never raised past here: the frames already stored stay stored."""
        rep = CaptureReport(waypoints=len(poses))

        async def at(i, pose):
            rep.reached += 1
            log.info("pose %d/%d reached at %s", i + 1, len(poses), np.round(pose.position_m, 2).tolist())
            if pose.capture:
                try:
                    await self.capture_here(pose.pitch_deg)
                except StoreFullError as e:  # nothing stored is touched; the flight ends (home)
                    raise FlightError(f"capture stopped: {e}") from e
                rep.frames += 1

        try:
            if takeoff:
                self._state(DroneState.TAKEOFF)
                await self.flight.takeoff(alt_m)
            self._state(state)
            rep.position_errors_m = await self.flight.fly_poses(poses, at, speed_mps)
            if land:
                self._state(DroneState.LANDING)
                await self.flight.land()
                self._state(DroneState.DONE)
            else:
                await self.flight.hold()
        except Exception as e:  # the autopilot, the pose source, the camera, the store, the link: the vehicle is made safe
            why = str(e) if isinstance(e, (FlightError, PoseError)) else f"{type(e).__name__}: {e}"
            log.error("flight aborted: %s", why)
            mode = await self.flight.abort()
            rep.error = f"{why} (vehicle: {mode or 'return and land not confirmed'})"
            self._state(DroneState.ABORTED, rep.error)
        return rep
