"""Frames -> nerfstudio-format datasets on disk, written atomically and resumable.

Per flight: ``ROOT/<drone>/<flight>/images/frame_<seq:06d>.jpg`` (the JPEG bytes exactly as
the drone stored them), ``meta/<seq:06d>.json`` (the frame's pose, intrinsics and capture
time) and ``transforms.json``. The meta files are the truth: a frame counts as ingested once
its meta file exists (written after its image), and ``transforms.json`` is regenerated from
them, so a process killed at any point restarts without losing or duplicating a frame.
Per mission: ``ROOT/transforms.json`` merges every flight of every drone, paths relative to
``ROOT``.

``transforms.json`` is written by :mod:`flynerf.shared.nsformat`.
"""

from __future__ import annotations

import json
import threading
from pathlib import Path


from flynerf.shared import geometry
from flynerf.shared.files import atomic_write
from flynerf.shared.messages import Frame, Intrinsics, check_id
from flynerf.shared.nsformat import FrameEntry, transforms_body

__all__ = ["FlightDataset", "write_merged", "atomic_write"]


def transforms_from_metas(metas: list[dict]) -> dict:
    """A nerfstudio ``transforms.json`` body from frame metas (sorted by the caller)."""
    entries = [
        FrameEntry(m["file_path"], geometry.pose_matrix(m["position_m"], m["quat_wxyz"]),
                   Intrinsics.from_dict(m["intrinsics"]),
                   {"drone_id": m["drone_id"], "flight_id": m["flight_id"], "seq": m["seq"],
                    "t_capture_s": m["t_capture_s"]})
        for m in metas
    ]
    return transforms_body(entries)


class FlightDataset:
    """The dataset of one (drone, flight); ``add`` is idempotent per sequence number."""

    def __init__(self, root: Path, drone_id: str, flight_id: str, fsync: bool = True):
        self.drone_id = check_id(drone_id, "drone_id")
        self.flight_id = check_id(flight_id, "flight_id")
        self.dir = Path(root) / drone_id / flight_id
        (self.dir / "images").mkdir(parents=True, exist_ok=True)
        (self.dir / "meta").mkdir(exist_ok=True)
        self.fsync = fsync
        self._lock = threading.Lock()
        self._metas: dict[int, dict] = {}
        for leftover in self.dir.glob("*/.tmp.*"):
            leftover.unlink(missing_ok=True)  # a write that a crash interrupted
        for p in (self.dir / "meta").glob("*.json"):
            if p.stem.isdigit():
                try:
                    self._metas[int(p.stem)] = json.loads(p.read_text())
                except (OSError, ValueError):
                    p.unlink(missing_ok=True)  # unreadable: the frame is fetched again
        self.dirty = True

    def __contains__(self, seq: int) -> bool:
        return seq in self._metas

    def __len__(self) -> int:
        return len(self._metas)

    def image_size(self) -> tuple[int, int] | None:
        """(width, height) of this flight's frames (its first one's), None before the first."""
        with self._lock:
            first = next(iter(self._metas.values()), None)
        return None if first is None else (int(first["intrinsics"]["width"]), int(first["intrinsics"]["height"]))

    def seqs(self) -> list[int]:
        with self._lock:
            return sorted(self._metas)

    def add(self, frame: Frame) -> bool:
        """Write one frame; False when it was already there (a duplicate)."""
        if (frame.drone_id, frame.flight_id) != (self.drone_id, self.flight_id):
            raise ValueError(f"frame of {frame.drone_id}/{frame.flight_id} given to {self.drone_id}/{self.flight_id}")
        with self._lock:
            if frame.seq in self._metas:
                return False
        name = f"frame_{frame.seq:06d}"
        atomic_write(self.dir / "images" / f"{name}.jpg", frame.image, self.fsync)
        if frame.depth is not None:
            (self.dir / "depth").mkdir(exist_ok=True)
            atomic_write(self.dir / "depth" / f"{name}.png", frame.depth, self.fsync)
        meta = {
            "drone_id": frame.drone_id,
            "flight_id": frame.flight_id,
            "seq": frame.seq,
            "t_capture_s": frame.t_capture_s,
            "position_m": list(frame.position_m),
            "quat_wxyz": list(frame.quat_wxyz),
            "intrinsics": frame.intrinsics.to_dict(),
            "file_path": f"images/{name}.jpg",
            "pose_source": frame.pose_source,
        }
        if frame.depth is not None:
            meta["depth_file_path"] = f"depth/{name}.png"
            meta["depth_scale_m"] = frame.depth_scale_m
        atomic_write(self.dir / "meta" / f"{frame.seq:06d}.json", json.dumps(meta).encode(), self.fsync)
        with self._lock:
            self._metas[frame.seq] = meta
            self.dirty = True
        return True

    def metas(self) -> list[dict]:
        with self._lock:
            return [self._metas[s] for s in sorted(self._metas)]

    def write_transforms(self) -> Path:
        """Regenerate ``transforms.json`` from the meta files (atomically)."""
        path = self.dir / "transforms.json"
        with self._lock:
            self.dirty = False
        body = transforms_from_metas(self.metas())
        try:
            atomic_write(path, json.dumps(body, indent=1).encode(), self.fsync)
        except BaseException:  # a full disk: written again at the next flush, not only after the next frame
            with self._lock:
                self.dirty = True
            raise
        return path


def write_merged(root: Path, flights: list[FlightDataset], fsync: bool = True) -> Path:
    """The mission dataset: every frame of ``flights`` in one ``ROOT/transforms.json``."""
    metas = []
    for ds in sorted(flights, key=lambda d: (d.drone_id, d.flight_id)):
        prefix = f"{ds.drone_id}/{ds.flight_id}/"
        metas.extend({**m, "file_path": prefix + m["file_path"]} for m in ds.metas())
    path = Path(root) / "transforms.json"
    atomic_write(path, json.dumps(transforms_from_metas(metas), indent=1).encode(), fsync)
    return path
