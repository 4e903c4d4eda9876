"""The live view: what the ground station sees, logged to Rerun (``rerun-sdk``, the optional
extra ``flynerf[rerun]``) as it happens — every ingested frame with its camera, each drone's
path, the quality field over the candidates, the low-quality regions the filter kept, the
plan, and both reconstructions' point clouds.

``target`` picks where it goes: ``spawn`` (a local viewer), ``HOST:PORT`` or a
``rerun+http://`` URL (a viewer already running elsewhere, e.g. ``rerun --serve``), or a path
ending in ``.rrd`` (a recording to open later with ``rerun FILE.rrd``).

World frame: ENU metres, Z up; cameras are OpenCV (x right, y down, z forward).
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

__all__ = ["LiveView", "LiveViewError"]


class LiveViewError(RuntimeError):
    pass


def _quality_colours(probs: np.ndarray) -> np.ndarray:
    """Red (0) -> yellow (0.5) -> green (1)."""
    p = np.clip(np.asarray(probs, float), 0, 1)[:, None]
    red = np.array([220, 40, 30.0])
    yellow = np.array([240, 200, 40.0])
    green = np.array([40, 190, 70.0])
    c = np.where(p < 0.5, red + (yellow - red) * (p / 0.5), yellow + (green - yellow) * ((p - 0.5) / 0.5))
    return c.astype(np.uint8)


class LiveView:
    def __init__(self, target: str, app_id: str = "flynerf", name: str | None = None):
        try:
            import rerun as rr
        except ImportError as e:
            raise LiveViewError(f"the live view needs rerun-sdk (pip install 'flynerf[rerun]'): {e}") from None
        self.rr = rr
        self.rec = rr.RecordingStream(app_id, recording_id=name)
        if target == "spawn":
            self.rec.spawn()
        elif target.endswith(".rrd"):
            Path(target).parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(target)
        elif target.startswith("rerun+http") or ":" in target:
            url = target if target.startswith("rerun+http") else f"rerun+http://{target}/proxy"
            self.rec.connect_grpc(url)
        else:
            raise LiveViewError(f"--rerun takes 'spawn', HOST:PORT, a rerun+http:// URL or a FILE.rrd, got {target!r}")
        self.target = target
        self._paths: dict[tuple[str, str], list] = {}
        self._lock = threading.Lock()
        self.logged = 0
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    def _time(self, t_s: float) -> None:
        self.rec.set_time("capture", timestamp=t_s)

    def frame(self, frame, t_s: float | None = None) -> None:
        """One ingested frame: its image at its camera, and the drone's path so far."""
        rr = self.rr
        self._time(frame.t_capture_s)
        c2w = frame.cam2world()
        cam = f"world/{frame.drone_id}/{frame.flight_id}/camera"
        i = frame.intrinsics
        self.rec.log(cam, rr.Transform3D(translation=c2w[:3, 3], mat3x3=c2w[:3, :3]))
        self.rec.log(f"{cam}/image", rr.Pinhole(focal_length=[i.fx, i.fy], principal_point=[i.cx, i.cy],
                                                 width=i.width, height=i.height, camera_xyz=rr.ViewCoordinates.RDF,
                                                 image_plane_distance=0.6))
        self.rec.log(f"{cam}/image", rr.EncodedImage(contents=frame.image, media_type="image/jpeg"))
        with self._lock:
            path = self._paths.setdefault((frame.drone_id, frame.flight_id), [])
            path.append(c2w[:3, 3].copy())
            pts = np.array(path)
        self.rec.log(f"world/{frame.drone_id}/{frame.flight_id}/path", rr.LineStrips3D([pts], radii=0.03))
        self.logged += 1

    def quality(self, positions: np.ndarray, probs: np.ndarray, threshold: float, low: np.ndarray | None = None,
                outlier: np.ndarray | None = None) -> None:
        """The quality field at the candidates (red low, green high); the kept low-quality
        regions and the disregarded outliers as their own layers."""
        rr = self.rr
        positions = np.asarray(positions, float).reshape(-1, 3)
        self.rec.log("world/quality/probability", rr.Points3D(positions, colors=_quality_colours(probs), radii=0.25,
                                                              labels=[f"{p:.2f}" for p in probs]), static=True)
        below = np.asarray(probs) < threshold
        self.rec.log("world/quality/below_threshold", rr.Points3D(positions[below], colors=[220, 40, 30], radii=0.12),
                     static=True)
        if low is not None:
            self.rec.log("world/quality/low_regions", rr.Points3D(positions[np.asarray(low, bool)], colors=[255, 0, 255],
                                                                  radii=0.35), static=True)
        if outlier is not None:
            self.rec.log("world/quality/outliers", rr.Points3D(positions[np.asarray(outlier, bool)], colors=[128, 128, 128],
                                                               radii=0.2), static=True)

    def plan(self, start, poses) -> None:
        """The plan: its route from the drone's position and its capture poses."""
        rr = self.rr
        pts = np.array([start] + [p.position_m for p in poses], float)
        self.rec.log("world/plan/route", rr.LineStrips3D([pts], colors=[0, 160, 255], radii=0.06), static=True)
        caps = np.array([p.position_m for p in poses if p.capture], float).reshape(-1, 3)
        self.rec.log("world/plan/captures", rr.Points3D(caps, colors=[0, 160, 255], radii=0.3), static=True)

    def point_cloud(self, name: str, points: np.ndarray, colours: np.ndarray) -> None:
        cols = np.asarray(colours)
        if cols.dtype != np.uint8:
            cols = (np.clip(cols, 0, 1) * 255 + 0.5).astype(np.uint8)
        self.rec.log(f"world/reconstruction/{name}", self.rr.Points3D(np.asarray(points, float), colors=cols, radii=0.04),
                     static=True)

    def note(self, text: str) -> None:
        self.rec.log("log", self.rr.TextLog(text))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
