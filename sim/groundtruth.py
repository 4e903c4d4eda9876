"""Ground truth in simulation: what an experiment's evaluation (never a mission's planning) may know.

Held-out poses are drawn uniformly from the flight volume, facing the look-at point, at least
``min_distance_m`` from every captured pose (a captured pose is a training view), at or above
the minimum altitude, and with the camera outside every object and at least a metre from the
nearest surface it sees (checked with the simulator's own renderer — this is evaluation).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from flynerf.shared import geometry
from flynerf.shared.codec import encode_jpeg
from flynerf.shared.messages import CapturePose, Intrinsics
from flynerf.shared.nsformat import FrameEntry, transforms_body
from flynerf.shared.survey import facing

from .camera import SimCamera
from .world import get_scene, render

__all__ = ["SimTruth"]


class SimTruth:
    """A simulated scene's true images and depths at any pose, and poses to evaluate at."""

    def __init__(self, scene):
        """``scene``: a scene name, or a :class:`~flynerf.sim.world.Scene` (a seeded variation)."""
        self.scene = get_scene(scene) if isinstance(scene, str) else scene

    def render(self, pose: CapturePose, intr: Intrinsics) -> np.ndarray:
        return self.render_rgbd(pose, intr)[0]

    def render_rgbd(self, pose: CapturePose, intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
        """The true image (H, W, 3) and z-depth (H, W; inf where a pixel sees the sky)."""
        c2w = geometry.cam2world_from_yaw_pitch(pose.position_m, pose.yaw_deg, pose.pitch_deg)
        out = render(self.scene, c2w, intr)
        return out.rgb.astype(np.float32), out.depth_m.astype(np.float32)

    def _clear(self, pose: CapturePose, min_depth_m: float = 1.0) -> bool:
        probe = Intrinsics(16, 12, 12.0, 12.0, 8.0, 6.0)
        out = render(self.scene, geometry.cam2world_from_yaw_pitch(pose.position_m, pose.yaw_deg, pose.pitch_deg), probe)
        d = out.depth_m[np.isfinite(out.depth_m)]
        return bool(len(d) == 0 or np.min(d) >= min_depth_m)

    def heldout_poses(self, n: int, volume: np.ndarray, look_at, captured: np.ndarray, min_distance_m: float,
                      min_alt_m: float, seed: int) -> list[CapturePose]:
        rng = np.random.default_rng(seed)
        lo, hi = np.asarray(volume, float)
        lo = lo.copy()
        lo[2] = max(lo[2], min_alt_m)
        out = []
        for _ in range(200 * n):
            if len(out) == n:
                break
            p = rng.uniform(lo, hi)
            if len(captured) and np.min(np.linalg.norm(captured - p, axis=1)) < min_distance_m:
                continue
            if np.linalg.norm(p - np.asarray(look_at)) < 3.0:
                continue
            pose = facing(p, look_at)
            if self._clear(pose):
                out.append(pose)
        if len(out) < n:
            raise RuntimeError(f"found only {len(out)} of {n} held-out poses clear of the captured ones")
        return out

    def capture_dataset(self, poses: list[CapturePose], intr: Intrinsics, out: Path) -> Path:
        """Render ``poses`` as the drone's camera would (JPEG, like the stream) into a
        nerfstudio folder."""
        out = Path(out)
        (out / "images").mkdir(parents=True, exist_ok=True)
        cam = SimCamera(self.scene, intr)
        entries = []
        for i, pose in enumerate(poses):
            c2w = geometry.cam2world_from_yaw_pitch(pose.position_m, pose.yaw_deg, pose.pitch_deg)
            rgb, _, _ = cam.capture(c2w)
            name = f"images/extra_{i:04d}.jpg"
            (out / name).write_bytes(encode_jpeg(rgb, 90))
            entries.append(FrameEntry(name, c2w, intr))
        (out / "transforms.json").write_text(json.dumps(transforms_body(entries), indent=1))
        return out / "transforms.json"
