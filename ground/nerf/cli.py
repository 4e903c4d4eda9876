"""``flynerf train | render | export``: the NeRF engine's commands."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from flynerf.shared.cliargs import image_size

# Each command imports what it runs inside itself (torch, onnxruntime, Zenoh, MAVSDK, the simulator):
# ``--help`` and every other command load none of it.

__all__ = ["main"]


def add_data_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("data", help="dataset folder (nerfstudio, instant-ngp or Blender format) or a sim scene name")
    p.add_argument("--downscale", type=float, default=1.0, help="divide image sides by this on load")
    p.add_argument("--max-size", type=int, default=None, help="cap the longer image side (pixels)")
    p.add_argument("--holdout-every", type=int, default=8, help="hold out every N-th view (not Blender)")
    p.add_argument("--max-test", type=int, default=None, help="evaluate on at most this many held-out views")
    p.add_argument("--views", type=int, default=60, help="views of a sim scene dataset")
    p.add_argument("--size", type=image_size, default=(128, 96), help="image size of a sim scene dataset")


def load_data(a):
    from .data import DatasetError, load_dataset
    from .sources import resolve_dataset

    try:
        root = resolve_dataset(a.data, a.views, a.size)
        return load_dataset(root, downscale=a.downscale, max_size=a.max_size, holdout_every=a.holdout_every,
                            max_test=a.max_test)
    except (DatasetError, FileNotFoundError) as e:
        raise SystemExit(f"flynerf: {e}") from None


def train_config(a):
    """The TrainConfig of the command line: ``--recipe``, the flags, then ``--set nerf.PATH=VALUE``."""
    from flynerf.ground.settings import SettingsError, parse_sets, replaced

    from .config import TrainConfig

    flip = {"auto": None, "on": True, "off": False}
    try:
        cfg = TrainConfig()
        if a.recipe == "mission":
            from flynerf.ground.mission.config import MISSION_NERF

            cfg = MISSION_NERF
        cfg = replaced(cfg, {"device": a.device, "seed": a.seed, "mixed_precision": flip[a.mixed_precision],
                             "rays_per_step": a.rays_per_step,
                             **({} if a.distortion is None else {"distortion": a.distortion}),
                             "model": {"pose_refine": a.pose_refine, "antialias": flip[a.antialias],
                                       **({} if a.sh_degree is None else {"field": {"sh_degree": a.sh_degree}})}})
        (sets,) = parse_sets(a.set, _recipe_root())
        return replaced(cfg, sets.get("nerf", {}), at="nerf.")
    except (SettingsError, ValueError) as e:
        raise SystemExit(f"flynerf: {e}") from None


def _recipe_root():
    """--set's root for the NeRF commands: its paths read ``nerf.PATH``, as the mission's do."""
    import dataclasses

    from .config import TrainConfig

    return dataclasses.make_dataclass("Recipe", [("nerf", TrainConfig, dataclasses.field(default=TrainConfig()))], frozen=True)


def add_train_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--steps", type=int, default=None, help="training steps")
    p.add_argument("--seconds", type=float, default=None,
                   help="training time budget (with --steps: a time limit only; the schedule follows the steps)")
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (a GPU runs the torch backend)")
    p.add_argument("--mixed-precision", choices=("auto", "on", "off"), default="auto",
                   help="bfloat16 autocast of the forward pass (auto: on CUDA only)")
    p.add_argument("--rays-per-step", type=int, default=None, help="rays a step (default: from the device)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--pose-refine", action="store_true", help="learn per-image camera corrections")
    p.add_argument("--sh-degree", type=int, default=None, help="view-dependent colour degree (0-3)")
    p.add_argument("--antialias", choices=("auto", "on", "off"), default="auto",
                   help="high-contrast pixels as the mean of several sub-pixel rays, in training and rendering "
                        "(auto: on for objects, off for scenes)")
    p.add_argument("--distortion", type=float, default=None,
                   help="weight of the distortion loss (mip-NeRF 360's; default: TrainConfig's)")
    p.add_argument("--recipe", choices=("engine", "mission"), default="engine",
                   help="start from the engine's defaults or from the mission's NeRF recipe (a drone survey in a "
                        "z-up frame with scene bounds: the open sky, far ground, box share and sky profile)")
    p.add_argument("--set", action="append", default=[], metavar="nerf.PATH=VALUE",
                   help="any training setting, e.g. nerf.model.sampler.open_sky=true, nerf.inner_share=0.85, "
                        "nerf.model.sky_profile=8, nerf.model.sampler.far_ground_m=40")


def _setup(device: str) -> None:
    import os

    import torch

    from .device import resolve_device

    try:
        resolve_device(device)
    except ValueError as e:
        raise SystemExit(f"flynerf: {e}") from None
    torch.set_num_threads(os.cpu_count() or 1)


def cmd_train(argv) -> int:
    p = argparse.ArgumentParser(prog="flynerf train", description="train a NeRF on a dataset")
    add_data_args(p)
    p.add_argument("--out", type=Path, required=True, help="run folder (resumed if it holds a run)")
    p.add_argument("--no-eval", action="store_true", help="skip the held-out evaluation at the end")
    p.add_argument("--checkpoint-every", type=float, default=60.0, help="seconds between checkpoints")
    add_train_args(p)
    a = p.parse_args(argv)
    if a.steps is None and a.seconds is None:
        p.error("give --steps or --seconds")
    _setup(a.device)
    from .data import DatasetError
    from .evaluate import evaluate, summary
    from .runfolder import resume
    from .trainer import Trainer

    ds = load_data(a)
    resumed = (a.out / "config.json").is_file()
    try:
        tr = resume(a.out, ds) if resumed else Trainer(ds, train_config(a))
    except DatasetError as e:
        raise SystemExit(f"flynerf: {e}") from None
    if resumed:
        print(f"resuming {a.out} at step {tr.step} ({tr.elapsed_s:.0f} s done)", file=sys.stderr, flush=True)
    info = tr.fit(seconds=a.seconds, steps=a.steps, checkpoint_dir=a.out, checkpoint_every_s=a.checkpoint_every)
    if not a.no_eval and len(ds.test_idx):
        views, vps = evaluate(tr.model, ds)
        info.update(summary(views), render_views_per_s=round(vps, 2), n_test=len(views))
        (a.out / "eval.json").write_text(json.dumps({**info, "views": [v.__dict__ for v in views]}, indent=1))
    print(json.dumps(info))
    return 0


def cameras_of(path: Path, size: tuple[int, int] | None = None, fov_deg: float = 69.4):
    """The cameras (OpenCV camera-to-world, intrinsics) of a ``transforms.json`` (its frames'
    poses and intrinsics; ``size`` for frames with no w/h and no image beside them) or of a
    JSON pose list ({position_m, yaw_deg, pitch_deg}; ``size``, default 320x180, and
    ``fov_deg`` horizontally). Raises ValueError (or OSError) saying what is wrong with the file."""
    import math

    from flynerf.shared import geometry
    from flynerf.shared.messages import Intrinsics

    from .data import cameras_from_transforms

    path = Path(path)
    try:
        body = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not JSON ({e})") from None
    if isinstance(body, dict) and "frames" in body:
        return cameras_from_transforms(path, size)
    from flynerf.shared.survey import load_poses

    w, h = size or (320, 180)
    f = 0.5 * w / math.tan(math.radians(fov_deg) / 2)
    k = Intrinsics(w, h, f, f, w / 2, h / 2)
    try:
        poses = load_poses(path)
    except (ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{path}: not a transforms file or a pose list ({e})") from None
    return [(geometry.cam2world_from_yaw_pitch(q.position_m, q.yaw_deg, q.pitch_deg), k) for q in poses]


def cmd_render(argv) -> int:
    p = argparse.ArgumentParser(prog="flynerf render", description="render a trained run at given poses")
    p.add_argument("run", type=Path)
    p.add_argument("--poses", type=Path, required=True,
                   help="a transforms.json (poses and intrinsics) or a JSON list of {position_m, yaw_deg, pitch_deg}")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--size", type=image_size, default=None,
                   help="image size for a pose list (default 320x180), or for a transforms file's frames "
                        "that have no w/h and no image beside it")
    p.add_argument("--fov-deg", type=float, default=69.4, help="horizontal field of view for a pose list")
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N")
    a = p.parse_args(argv)
    _setup(a.device)

    import numpy as np
    from PIL import Image

    from flynerf.shared.codec import encode_depth_png

    from .render import render_view
    from .runfolder import load_run

    try:
        model, _ = load_run(a.run, a.device)
        cams = cameras_of(a.poses, a.size, a.fov_deg)
    except (OSError, ValueError) as e:
        raise SystemExit(f"flynerf render: {e}") from None
    a.out.mkdir(parents=True, exist_ok=True)
    for i, (c2w, k) in enumerate(cams):
        v = render_view(model, c2w, k)
        Image.fromarray((v.rgb * 255 + 0.5).astype(np.uint8)).save(a.out / f"render_{i:05d}.png")
        (a.out / f"depth_{i:05d}.png").write_bytes(encode_depth_png(np.where(v.acc > 0.5, v.depth, 0)))
        print(f"\rrendered {i + 1}/{len(cams)}", end="", file=sys.stderr)
    print(file=sys.stderr)
    print(a.out)
    return 0


def cmd_export(argv) -> int:
    p = argparse.ArgumentParser(prog="flynerf export", description="export a point cloud and a mesh (PLY)")
    p.add_argument("run", type=Path)
    p.add_argument("--pointcloud", type=Path, default=None)
    p.add_argument("--mesh", type=Path, default=None)
    p.add_argument("--max-points", type=int, default=200_000)
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N")
    a = p.parse_args(argv)
    if a.pointcloud is None and a.mesh is None:
        p.error("give --pointcloud and/or --mesh")
    _setup(a.device)
    from .data import load_dataset
    from .export import mesh, point_cloud, write_mesh, write_point_cloud
    from .runfolder import load_run

    model, body = load_run(a.run, a.device)
    if a.pointcloud is not None:
        ds = load_dataset(body["dataset"], **body.get("load", {}))
        pts, cols = point_cloud(model, ds, a.max_points)
        write_point_cloud(a.pointcloud, pts, cols)
        print(f"{a.pointcloud}: {len(pts)} points")
    if a.mesh is not None:
        v, f, c = mesh(model)
        write_mesh(a.mesh, v, f, c)
        print(f"{a.mesh}: {len(v)} vertices, {len(f)} faces")
    return 0


COMMANDS = {"train": cmd_train, "render": cmd_render, "export": cmd_export}


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in COMMANDS:
        print("usage: flynerf {train,render,export} ...", file=sys.stderr)
        return 2
    return COMMANDS[argv[0]](argv[1:])
