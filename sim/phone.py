"""A handheld phone capture of a simulated scene, in instant-ngp format: a stand-in for the real
captures the NeRF engine is judged on (about 60 views of about 240 px, instant-ngp
``transforms.json``), made from a world whose ground truth we know.

What it imitates, and how:

* **the walk**: a person circling the scene's centre once at eye height (``eye_height_m``, with
  a bob of a few centimetres), the phone pointed at the centre with hand shake (a few degrees
  of yaw, pitch and roll, ``shake_deg``), the frames taken at even steps of a video of the walk;
* **the camera**: 4:3, about 65 degrees across, mild barrel distortion (OpenCV k1 k2 p1 p2, as
  COLMAP's OPENCV model estimates a phone's), each pixel the box-filtered mean of
  ``supersample`` x ``supersample`` samples (a sensor integrates its pixel);
* **the phone's processing**: auto exposure (a gain per frame, log-normal with
  ``exposure_sigma``), sensor noise, JPEG at ``jpeg_quality``;
* **what COLMAP and instant-ngp's ``colmap2nerf.py`` write**: OpenGL camera-to-world poses in a
  frame of their own (z up, the origin at the point the cameras look at, scaled so that the
  cameras are 4 units from it on average, turned about z by an arbitrary angle), ``fl_x``,
  ``camera_angle_x``, the distortion terms, and ``aabb_scale`` 16 (an unbounded scene). COLMAP's
  poses are good to a fraction of a pixel; these are exact unless ``pose_noise_m`` (world metres)
  and ``pose_noise_deg`` are set (see :func:`flynerf.sim.dataset.estimated_pose`).

The dataset-from-world similarity is kept under a key of our own,
``flynerf_world_from_dataset`` (4x4, world = M @ dataset, scale included), so tests can check
conventions; instant-ngp and the loader ignore it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from flynerf.shared import geometry
from flynerf.shared.messages import Intrinsics

from .dataset import estimated_pose
from .world import Scene, get_scene, render

__all__ = ["walk_poses", "walk_radius", "render_phone_dataset", "PHONE_DISTORTION", "WALK_RADIUS_M"]

#: a phone main camera's residual distortion as COLMAP's OPENCV model finds it (barrel)
PHONE_DISTORTION = (-0.06, 0.02, 0.0005, -0.0004)

#: walks chosen by looking: monument's passes between its plinth and its arches, courtyard's
#: goes round the outside of its walls, inside the trees
WALK_RADIUS_M = {"monument": 7.5, "courtyard": 11.0}


def walk_radius(scene: Scene) -> float:
    """:data:`WALK_RADIUS_M`, else a circle just outside the scene's bounds."""
    if scene.name in WALK_RADIUS_M:
        return WALK_RADIUS_M[scene.name]
    lo, hi = scene.bounds_array()
    return 0.5 * float(np.linalg.norm(hi[:2] - lo[:2])) + 1.0


def walk_poses(scene: Scene, n: int, radius_m: float, eye_height_m: float = 1.5, shake_deg: float = 2.0,
               target=None, seed: int = 0) -> list[np.ndarray]:
    """OpenCV camera-to-world poses of ``n`` frames of one walk around ``target`` at
    ``radius_m``; refused if the walk passes through an object. ``target`` defaults to the
    scene's look-at point raised to half the height of the scene's bounds (a person aims at
    the middle of what they film)."""
    rng = np.random.default_rng(seed)
    if target is None:
        target = (scene.look_at[0], scene.look_at[1], 0.5 * float(scene.bounds_array()[1, 2]))
    target = np.asarray(target, dtype=float)
    start = rng.uniform(0, 2 * math.pi)
    out = []
    for i in range(n):
        a = start + 2 * math.pi * i / n
        r = radius_m * (1 + 0.04 * math.sin(3 * a + 1.0))  # nobody walks a perfect circle
        eye = np.array([target[0] + r * math.cos(a), target[1] + r * math.sin(a),
                        eye_height_m + 0.04 * math.sin(2 * math.pi * 2.3 * i / n)])
        for p in scene.primitives:
            lo, hi = p.aabb
            if np.all(eye >= lo - 0.3) and np.all(eye <= hi + 0.3):
                raise ValueError(f"a walk of radius {radius_m} m around ({_xyz(target)}) passes through an object "
                                 f"of scene {scene.name!r} near ({_xyz(eye)}); choose another radius")
        c2w = geometry.look_at_cam2world(eye, target)
        yaw, pitch, roll = np.radians(rng.normal(0, shake_deg, 3))
        shake = _rot_z(roll) @ _rot_x(pitch) @ _rot_y(yaw)  # in the camera frame (OpenCV)
        c2w[:3, :3] = c2w[:3, :3] @ shake
        out.append(c2w)
    return out


def _xyz(p) -> str:
    return ", ".join(f"{float(v):.2f}" for v in p)


def _rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _dataset_frame(c2ws: list[np.ndarray], rng: np.random.Generator) -> np.ndarray:
    """colmap2nerf's normalisation as a world-from-dataset similarity: origin at the point
    nearest every optical axis, cameras 4 units from it on average, z up, any heading."""
    centre = geometry.nearest_point_to_lines([c[:3, 3] for c in c2ws], [c[:3, 2] for c in c2ws])
    scale = float(np.mean([np.linalg.norm(c[:3, 3] - centre) for c in c2ws])) / 4.0
    m = np.eye(4)
    m[:3, :3] = scale * _rot_z(rng.uniform(0, 2 * math.pi))
    m[:3, 3] = centre
    return m


def render_phone_dataset(scene: Scene | str, out: Path, n: int = 60, width: int = 240, radius_m: float | None = None,
                         eye_height_m: float = 1.5, hfov_deg: float = 65.0,
                         distortion: tuple[float, float, float, float] | None = PHONE_DISTORTION,
                         supersample: int = 2, exposure_sigma: float = 0.12, noise_std: float = 0.01,
                         jpeg_quality: int = 90, shake_deg: float = 2.0, pose_noise_m: float = 0.0,
                         pose_noise_deg: float = 0.0, exact_every: int = 0, seed: int = 0, progress=None) -> Path:
    """Render the walk into ``out/images/NNNN.jpg`` + ``out/transforms.json`` (instant-ngp).
    ``radius_m`` defaults to :func:`walk_radius`."""
    from PIL import Image

    scene = get_scene(scene) if isinstance(scene, str) else scene
    if supersample < 1:
        raise ValueError(f"supersample must be at least 1, got {supersample}")
    if n < 2 or width < 8:
        raise ValueError(f"need at least 2 frames of at least 8 px, got {n} of {width} px")
    height = round(width * 3 / 4)
    f = 0.5 * width / math.tan(math.radians(hfov_deg) / 2)
    intr = Intrinsics(width, height, f, f, width / 2 + 0.3, height / 2 - 0.2, distortion)
    big = intr.scaled(supersample)
    rng = np.random.default_rng((seed, 1))
    pose_rng = np.random.default_rng((seed, 3))  # its own: the images do not depend on the noise
    radius_m = walk_radius(scene) if radius_m is None else radius_m
    poses = walk_poses(scene, n, radius_m, eye_height_m, shake_deg, seed=seed)
    world_from_ds = _dataset_frame(poses, rng)
    ds_from_world = np.linalg.inv(world_from_ds)
    scale = float(np.cbrt(np.linalg.det(world_from_ds[:3, :3])))
    out = Path(out)
    (out / "images").mkdir(parents=True, exist_ok=True)
    frames = []
    for i, c2w in enumerate(poses):
        r = render(scene, c2w, big)
        rgb = r.rgb.reshape(height, supersample, width, supersample, 3).mean((1, 3))
        rgb = rgb * math.exp(rng.normal(0, exposure_sigma))
        rgb = rgb + rng.normal(0, 1, rgb.shape) * noise_std * np.sqrt(np.clip(rgb, 0, None) + 0.05)
        img = (np.clip(rgb, 0, 1) * 255 + 0.5).astype(np.uint8)
        name = f"images/{i:04d}.jpg"
        Image.fromarray(img).save(out / name, quality=jpeg_quality)
        ds = ds_from_world @ estimated_pose(c2w, i, pose_rng, pose_noise_m, pose_noise_deg, exact_every)
        ds[:3, :3] /= np.linalg.norm(ds[:3, :3], axis=0)  # a rotation again (the scale is in the translation)
        frames.append({"file_path": f"./{name}", "sharpness": 100.0,
                       "transform_matrix": geometry.opengl_from_opencv_c2w(ds).tolist()})
        if progress is not None:
            progress(i + 1, n)
    k1, k2, p1, p2 = distortion or (0.0, 0.0, 0.0, 0.0)
    body = {"camera_angle_x": 2 * math.atan(0.5 * width / intr.fx), "camera_angle_y": 2 * math.atan(0.5 * height / intr.fy),
            "fl_x": intr.fx, "fl_y": intr.fy, "k1": k1, "k2": k2, "p1": p1, "p2": p2,
            "cx": intr.cx, "cy": intr.cy, "w": width, "h": height, "aabb_scale": 16, "frames": frames,
            "flynerf_world_from_dataset": world_from_ds.tolist(),
            "flynerf_source": {"scene": scene.name, "scene_seed": scene.seed, "seed": seed, "radius_m": radius_m,
                               "metres_per_unit": scale}}
    (out / "transforms.json").write_text(json.dumps(body, indent=1))
    return out / "transforms.json"
