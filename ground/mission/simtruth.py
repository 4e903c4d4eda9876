"""Ground truth in simulation: what the mission's evaluation (never its planning) may know.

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
from flynerf.shared.messages import CapturePose, Intrinsics
from flynerf.shared.nsformat import FrameEntry, transforms_body
from flynerf.shared.survey import facing

__all__ = ["SimTruth", "far_error", "matched_at_db", "truth_quality"]


def truth_quality(psnr_db, threshold: float = 0.7, at_db: float = 20.0, scale_db: float = 2.0) -> np.ndarray:
    """A quality in (0, 1) from renders' true PSNR, for the oracle arm (``MissionConfig.oracle_baseline``):
    logistic in dB, rising by one logit per ``scale_db``, and equal to ``threshold`` at ``at_db``
    (the PSNR bound of the evaluator's label rule), so the filter's threshold falls where the
    evaluator's own labels would put it. Infinite PSNR (an exact render) gives 1."""
    if scale_db <= 0:
        raise ValueError(f"scale_db must be positive, got {scale_db}")
    if not 0.0 < threshold < 1.0:
        raise ValueError(f"threshold is a probability in (0, 1), got {threshold}")
    p = np.asarray(psnr_db, float)
    if np.isnan(p).any():
        raise ValueError("a PSNR is NaN")
    z = (np.minimum(p, 1e3) - at_db) / scale_db + np.log(threshold / (1 - threshold))
    return 1.0 / (1.0 + np.exp(-z))


def matched_at_db(psnr_db, n_low: int) -> float:
    """The PSNR bound that puts ``n_low`` of these renders under it, ties at the bound aside
    (half-way between the ``n_low``-th and the next lowest true PSNR): :func:`truth_quality`
    with it as ``at_db`` marks as many candidates low as a quality map that marked
    ``n_low``, so the oracle arm's selection has as large a low set to spend the same budget
    on. ``n_low`` 0: below the lowest; all: above the highest (by a dB)."""
    p = np.sort(np.minimum(np.asarray(psnr_db, float).reshape(-1), 1e3))
    if not len(p):
        raise ValueError("no PSNR to match")
    if np.isnan(p).any():
        raise ValueError("a PSNR is NaN")
    if isinstance(n_low, bool) or not 0 <= int(n_low) <= len(p) or int(n_low) != n_low:
        raise ValueError(f"n_low must be a whole number in [0, {len(p)}], got {n_low!r}")
    n = int(n_low)
    if n == 0:
        return float(p[0] - 1.0)
    if n == len(p):
        return float(p[-1] + 1.0)
    return float((p[n - 1] + p[n]) / 2)


def far_error(render: np.ndarray, truth: np.ndarray, depth: np.ndarray, far_m: float) -> tuple[float, float]:
    """Where a render's error lies: the share of its squared error (against ``truth``, both
    (H, W, 3) in [0, 1], the render clipped as PSNR does) on pixels whose true z-depth
    ``depth`` (H, W) is at least ``far_m`` or the sky (inf), and the share of such pixels.
    What no capture inside the flight volume can do much about shows as a large first number
    (0 for an exact render)."""
    render, truth = np.asarray(render, np.float64), np.asarray(truth, np.float64)
    depth = np.asarray(depth, np.float64)
    if render.shape != truth.shape or render.ndim != 3 or depth.shape != render.shape[:2]:
        raise ValueError(f"need a render and a truth of one (H, W, 3) shape and an (H, W) depth: got "
                         f"{render.shape}, {truth.shape}, {depth.shape}")
    if not far_m > 0:
        raise ValueError(f"far_m must be positive, got {far_m}")
    err = ((np.clip(render, 0, 1) - truth) ** 2).sum(axis=2)
    far = ~(depth < far_m)  # inf and NaN (sky) count as far
    total = float(err.sum())
    return (float(err[far].sum()) / total if total > 0 else 0.0), float(far.mean())


class SimTruth:
    def __init__(self, scene):
        """``scene``: a scene name, or a :class:`~flynerf.sim.world.Scene` (a seeded variation)."""
        from flynerf.sim.world import get_scene

        self.scene = get_scene(scene) if isinstance(scene, str) else scene

    def render(self, pose: CapturePose, intr: Intrinsics) -> np.ndarray:
        return self.render_rgbd(pose, intr)[0]

    def render_rgbd(self, pose: CapturePose, intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
        """The true image (H, W, 3) and z-depth (H, W; inf where a pixel sees the sky)."""
        from flynerf.sim.world import render

        c2w = geometry.cam2world_from_yaw_pitch(pose.position_m, pose.yaw_deg, pose.pitch_deg)
        out = render(self.scene, c2w, intr)
        return out.rgb.astype(np.float32), out.depth_m.astype(np.float32)

    def _clear(self, pose: CapturePose, min_depth_m: float = 1.0) -> bool:
        from flynerf.sim.world import render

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
        from flynerf.shared.codec import encode_jpeg
        from flynerf.sim.camera import SimCamera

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
