"""Render a nerfstudio-format dataset of a simulated scene from chosen poses."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from flynerf.shared import geometry
from flynerf.shared.codec import encode_depth_png
from flynerf.shared.messages import CapturePose, Intrinsics
from flynerf.shared.nsformat import FrameEntry, transforms_body
from flynerf.shared.survey import load_poses, rectangle_survey, sphere_poses

from .camera import CameraRealism, SimCamera
from .world import Scene, get_scene

__all__ = ["survey_poses", "eval_sphere_poses", "poses_for", "render_dataset", "estimated_pose"]


def survey_poses(scene: Scene, n: int = 40, alt_m: float | None = None, margin_m: float = 4.0,
                 above_m: float = 2.0) -> list[CapturePose]:
    """The paper's first flight: a rectangle around the scene at one altitude (``alt_m``, by
    default ``above_m`` over the top of the scene)."""
    lo, hi = scene.bounds_array()
    alt = alt_m if alt_m is not None else float(hi[2] + above_m)
    return rectangle_survey(lo[:2], hi[:2], alt, scene.look_at, margin_m=margin_m, n_poses=n)


def eval_sphere_poses(scene: Scene, n: int = 40, seed: int = 0) -> list[CapturePose]:
    """Poses spread over a sphere band around the scene (for held-out views)."""
    lo, hi = scene.bounds_array()
    radius = 0.5 * float(np.linalg.norm(hi[:2] - lo[:2])) + 3.0
    return sphere_poses(scene.look_at, radius, n, 15.0, 65.0, seed=seed)


def poses_for(scene: Scene, spec: str, n: int, seed: int = 0) -> list[CapturePose]:
    if spec == "survey":
        return survey_poses(scene, n)
    if spec == "sphere":
        return eval_sphere_poses(scene, n, seed)
    if Path(spec).is_file():
        return load_poses(Path(spec))
    raise ValueError(f"--poses must be 'survey', 'sphere' or a JSON file of poses, got {spec!r}")


def estimated_pose(c2w: np.ndarray, index: int, rng: np.random.Generator, metres: float = 0.0,
                   degrees: float = 0.0, exact_every: int = 0) -> np.ndarray:
    """The pose a dataset writes for a camera at ``c2w``: off by the error of a pose estimate (a
    shift of ``metres`` and a turn about the camera's centre of ``degrees``, standard deviations
    per axis), except on every ``exact_every``-th frame (0: none), which keeps its true pose, so
    that frames a loader holds out with the same period judge the NeRF against the true views."""
    out = np.array(c2w, dtype=float)
    if (metres <= 0 and degrees <= 0) or (exact_every > 0 and index % exact_every == 0):
        return out
    from scipy.spatial.transform import Rotation

    out[:3, 3] += rng.normal(0, metres, 3)
    out[:3, :3] = Rotation.from_rotvec(rng.normal(0, degrees, 3), degrees=True).as_matrix() @ out[:3, :3]
    return out


def render_dataset(scene: Scene | str, poses: list[CapturePose], out: Path, intrinsics: Intrinsics | None = None,
                   downscale: float = 6.0, realism: CameraRealism = CameraRealism(), depth: bool = False,
                   progress=None, pose_noise_m: float = 0.0, pose_noise_deg: float = 0.0, exact_every: int = 0,
                   seed: int = 0) -> Path:
    """Render ``poses`` of ``scene`` into ``out/images`` + ``out/transforms.json``; the written
    poses carry the error of :func:`estimated_pose` (none by default)."""
    from PIL import Image

    scene = get_scene(scene) if isinstance(scene, str) else scene
    cam = SimCamera(scene, intrinsics, downscale, realism, with_depth=depth)
    out = Path(out)
    (out / "images").mkdir(parents=True, exist_ok=True)
    if depth:
        (out / "depth").mkdir(exist_ok=True)
    entries = []
    rng = np.random.default_rng((seed, 2))
    for i, pose in enumerate(poses):
        c2w = geometry.cam2world_from_yaw_pitch(pose.position_m, pose.yaw_deg, pose.pitch_deg)
        rgb, dep, _ = cam.capture(c2w)
        name = f"frame_{i:05d}"
        Image.fromarray(rgb).save(out / "images" / f"{name}.png")
        extra = {}
        if dep is not None:
            (out / "depth" / f"{name}.png").write_bytes(encode_depth_png(dep))
            extra = {"depth_file_path": f"depth/{name}.png"}
        written = estimated_pose(c2w, i, rng, pose_noise_m, pose_noise_deg, exact_every)
        entries.append(FrameEntry(f"images/{name}.png", written, cam.intrinsics, extra))
        if progress is not None:
            progress(i + 1, len(poses))
    lo, hi = scene.bounds_array()
    body = transforms_body(entries, scene=scene.name, scene_seed=scene.seed,
                           scene_bounds=[lo.tolist(), hi.tolist()], look_at=list(scene.look_at))
    (out / "transforms.json").write_text(json.dumps(body, indent=1))
    return out / "transforms.json"
