"""Capture -> store -> publish, one frame at a time, and the status that tells how far it got."""

from __future__ import annotations

import threading
import time

import numpy as np

from flynerf.shared import geometry
from flynerf.shared.codec import encode_depth_png, encode_jpeg
from flynerf.shared.messages import Frame, Status, encode
from flynerf.shared.states import DroneState

from .camera.base import CapturedImage
from .link import DroneLink
from .store import CaptureStore

__all__ = ["FrameStreamer"]


class FrameStreamer:
    """Turns captured images into stored, published :class:`Frame` messages.

    The frame is on disk before it is published. ``skip_publish`` names sequence numbers that
    are stored but not published (a test of the ground's recovery through the queryable).
    A status thread publishes :class:`Status` with the flight's last stored seq every
    ``status_period_s`` so the ground can notice frames missing at the tail.
    """

    def __init__(self, store: CaptureStore, link: DroneLink | None, drone_id: str, flight_id: str,
                 jpeg_quality: int = 90, skip_publish: frozenset[int] = frozenset(),
                 status_period_s: float = 0.5):
        self.store = store
        self.link = link
        self.drone_id = drone_id
        self.flight_id = flight_id
        self.jpeg_quality = jpeg_quality
        self.skip_publish = frozenset(skip_publish)
        self.state = DroneState.IDLE
        self.message = ""
        self.planned = 0  #: captures the current flight plans (the status carries it)
        self.published = 0
        self._stop = threading.Event()
        self._status_thread = None
        if link is not None and status_period_s > 0:
            self._status_thread = threading.Thread(
                target=self._status_loop, args=(status_period_s,), name="status", daemon=True
            )
            self._status_thread.start()

    def capture(self, img: CapturedImage, cam2world: np.ndarray | None = None,
                pose_source: str = "source") -> Frame:
        """Store and publish one image with its OpenCV camera-to-world pose."""
        c2w = img.cam2world if cam2world is None else cam2world
        if c2w is None:
            raise ValueError("a frame needs a pose: the source gave none and none was passed")
        position, quat = geometry.pose_from_matrix(c2w)
        jpeg = img.jpeg if img.jpeg is not None else encode_jpeg(img.rgb, self.jpeg_quality)
        depth = encode_depth_png(img.depth_m) if img.depth_m is not None else None
        seq = self.store.next_seq(self.flight_id)
        frame = Frame(
            drone_id=self.drone_id,
            flight_id=self.flight_id,
            seq=seq,
            t_capture_s=img.t_capture_s,
            position_m=tuple(float(x) for x in position),
            quat_wxyz=tuple(float(x) for x in quat),
            intrinsics=img.intrinsics,
            image=jpeg,
            depth=depth,
            pose_source=pose_source,
        )
        raw = encode(frame)
        self.store.put(self.flight_id, seq, raw)
        if self.link is not None and seq not in self.skip_publish:
            self.link.publish_frame(raw)
            self.published += 1
        return frame

    def status(self) -> Status:
        seqs = self.store.seqs(self.flight_id)
        return Status(
            drone_id=self.drone_id,
            t_s=time.time(),
            state=self.state,
            flight_id=self.flight_id,
            last_seq=seqs[-1] if seqs else -1,
            frames_stored=len(seqs),
            message=self.message,
            link_errors=sum(self.link.errors.values()) if self.link is not None else 0,
            planned=self.planned,
        )

    def publish_status(self) -> None:
        if self.link is not None:
            self.link.publish_status(self.status())

    def _status_loop(self, period_s: float) -> None:
        while not self._stop.wait(period_s):
            self.publish_status()

    def close(self) -> None:
        self._stop.set()
        if self._status_thread is not None:
            self._status_thread.join(timeout=2.0)
