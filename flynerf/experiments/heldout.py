"""The held-out evaluation of a simulated mission: poses no arm trained on, their true images
and depths, every arm's renders there against the truth, and the per-view metrics table."""

from __future__ import annotations

import json

import numpy as np
from PIL import Image

from flynerf.ground.metrics import psnr, ssim
from flynerf.ground.mission import Mission
from flynerf.ground.nerf.render import render_view
from flynerf.shared.files import write_json
from flynerf.shared.geometry import cam2world_from_yaw_pitch
from flynerf.shared.survey import load_poses
from flynerf.sim.groundtruth import SimTruth

from .arms import arm_selection

__all__ = ["far_error", "heldout_poses", "eval_model", "gather_metrics"]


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


def heldout_poses(m: Mission, truth: SimTruth, ecfg, arms: tuple[str, ...]) -> dict:
    """Held-out poses far from every pose any arm trains on (the survey, the plan and each of
    ``arms``' extra poses), and a sample of the candidates; their true images (and the
    held-out views' depths) under ``eval/``."""
    c = m.cfg
    cands = m.quality().candidates
    plan = json.loads((m.out / "plan.json").read_text())
    used = [m.captured_positions([c.survey_flight]), np.array([p["position_m"] for p in plan["poses"]])]
    for kind in arms:
        used.append(cands.positions[arm_selection(m, kind)])
    used = np.concatenate([u.reshape(-1, 3) for u in used])
    poses = truth.heldout_poses(ecfg.eval_poses, np.array([c.geofence_lo, c.geofence_hi]), m.look_at(), used,
                                ecfg.eval_min_distance_m, c.min_alt_m, c.seed + 1000)
    rng = np.random.default_rng(c.seed + 7)
    cidx = np.sort(rng.choice(len(cands), size=min(ecfg.candidate_eval_max, len(cands)), replace=False))
    intr = m.intrinsics()
    sets = {"heldout": poses, "candidates": [cands.poses[i] for i in cidx]}
    (m.out / "eval").mkdir(parents=True, exist_ok=True)
    for name, ps in sets.items():
        rgbd = [truth.render_rgbd(p, intr) for p in ps]
        np.save(m.out / "eval" / f"gt_{name}.npy", np.stack([rgb for rgb, _ in rgbd]).astype(np.float16))
        if name == "heldout":  # the report's far-error figures are the held-out views'
            np.save(m.out / "eval" / "gt_heldout_depth.npy", np.stack([d for _, d in rgbd]).astype(np.float16))
    write_json(m.out / "eval" / "heldout_poses.json", {"poses": [p.to_dict() for p in poses]})
    write_json(m.out / "eval" / "candidate_poses.json", {"index": cidx.tolist(),
                                                       "poses": [cands.poses[i].to_dict() for i in cidx]})
    return {"poses": len(poses), "candidate_poses": len(cidx)}


def eval_model(m: Mission, name: str, far_m: float) -> dict:
    """Render run ``name`` at the held-out poses (and, for flights I and II, at the candidate
    poses) and compare with the ground truth: ``eval/views_<set>_<name>.json``, and the first
    six renders of each set as PNGs."""
    intr = m.intrinsics()
    model = m.model(name)
    res = {}
    renders = m.out / "eval" / "renders"
    renders.mkdir(parents=True, exist_ok=True)
    for set_name in ("heldout", "candidates") if name in ("I", "II") else ("heldout",):
        poses = load_poses(m.out / "eval" / f"{'heldout' if set_name == 'heldout' else 'candidate'}_poses.json")
        gts = np.load(m.out / "eval" / f"gt_{set_name}.npy").astype(np.float32)
        dpath = m.out / "eval" / f"gt_{set_name}_depth.npy"
        depths = np.load(dpath).astype(np.float32) if dpath.is_file() else [None] * len(gts)  # none: candidates
        rows = []
        for k, (p, g, dep) in enumerate(zip(poses, gts, depths)):
            v = render_view(model, cam2world_from_yaw_pitch(p.position_m, p.yaw_deg, p.pitch_deg), intr).rgb
            rows.append({"psnr": psnr(v, g), "ssim": ssim(v, g)})
            if dep is not None:
                share, pixels = far_error(v, g, dep, far_m)
                rows[-1].update(far_error=round(share, 4), far_pixels=round(pixels, 4))
            if k < 6:
                Image.fromarray((v * 255 + 0.5).astype(np.uint8)).save(renders / f"{set_name}_{k}_{name}.png")
                if not (renders / f"{set_name}_{k}_gt.png").is_file():
                    Image.fromarray((np.clip(g, 0, 1) * 255 + 0.5).astype(np.uint8)).save(renders / f"{set_name}_{k}_gt.png")
        write_json(m.out / "eval" / f"views_{set_name}_{name}.json", rows)
        res[f"{set_name}_psnr_mean"] = round(float(np.mean([r["psnr"] for r in rows])), 3)
        m.say(f"  {set_name} {name}: mean PSNR {res[f'{set_name}_psnr_mean']:.2f} dB")
    return res


def gather_metrics(m: Mission) -> dict:
    """Every model's per-view metrics in ``eval/metrics.json``."""
    views = {}
    for f in sorted((m.out / "eval").glob("views_*_*.json")):
        set_name, model = f.stem.split("_", 2)[1:]
        views[f"{set_name}/{model}"] = json.loads(f.read_text())
    cidx = json.loads((m.out / "eval" / "candidate_poses.json").read_text())["index"]
    write_json(m.out / "eval" / "metrics.json", {"candidate_index": cidx, "views": views})
    return {"sets": sorted(views)}
