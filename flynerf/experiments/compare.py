"""Simulated missions of one scene judged on one held-out set.

Each mission draws its held-out poses away from every pose its own arms trained on, so two
missions whose plans differ are judged on different poses. Here the poses are the union of
theirs, kept where a pose lies at least ``min_distance_m`` from every pose any of the missions
trained any arm on, and every mission's NeRFs are rendered and scored there against the truth.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from flynerf.ground.metrics import psnr, quantiles
from flynerf.ground.nerf.data import cameras_from_transforms
from flynerf.ground.nerf.render import render_view
from flynerf.ground.nerf.runfolder import load_run
from flynerf.shared.geometry import cam2world_from_yaw_pitch
from flynerf.shared.messages import CapturePose
from flynerf.shared.survey import load_poses
from flynerf.sim.groundtruth import SimTruth

__all__ = ["ARMS", "common_poses", "compare_missions"]

ARMS = ("I", "II", "random", "farthest", "oracle")  #: the runs compared, where a mission has them


def common_poses(heldout: list[list[CapturePose]], trained: np.ndarray, min_distance_m: float) -> list[CapturePose]:
    """The union of several missions' held-out poses, in order, kept where a pose lies at least
    ``min_distance_m`` from each of the (M, 3) ``trained`` positions."""
    if not min_distance_m >= 0:
        raise ValueError(f"min_distance_m must be a distance >= 0, got {min_distance_m}")
    trained = np.asarray(trained, float).reshape(-1, 3)
    out = []
    for poses in heldout:
        for p in poses:
            if not len(trained) or np.linalg.norm(trained - np.asarray(p.position_m), axis=1).min() >= min_distance_m:
                out.append(p)
    return out


def _trained_positions(mission: Path) -> np.ndarray:
    """Every camera position any arm of ``mission`` trained on (each ``train/<arm>/``)."""
    pos = [c2w[:3, 3] for t in sorted((mission / "train").glob("*/transforms.json"))
           for c2w, _ in cameras_from_transforms(t)]
    return np.array(pos).reshape(-1, 3)


def compare_missions(missions: list[Path], min_distance_m: float = 2.0, say=lambda line: None) -> dict:
    """Every run of ``ARMS`` each mission folder holds, scored on the common held-out poses:
    ``{"scene", "poses", "runs": {"<folder>/<arm>": {"psnr_q10", "psnr_q25", "psnr_mean"}}}``."""
    missions = [Path(m) for m in missions]
    scenes = set()
    for m in missions:
        for need in ("report.json", "eval/heldout_poses.json", "train/I/transforms.json"):
            if not (m / need).is_file():
                raise ValueError(f"{m}: no {need} (a finished simulated mission's folder, e.g. DEMO/mission)")
        scenes.add(json.loads((m / "report.json").read_text()).get("scene"))
    if len(scenes) != 1 or None in scenes:
        raise ValueError(f"the missions must be of one simulated scene, got {sorted(map(str, scenes))}")
    intrinsics = [cameras_from_transforms(m / "train" / "I" / "transforms.json")[0][1] for m in missions]
    cams = {(k.width, k.height, round(k.fx, 3), round(k.fy, 3)) for k in intrinsics}
    if len(cams) != 1:
        raise ValueError(f"the missions' cameras differ ({sorted(cams)}): their renders cannot be compared")
    trained = np.concatenate([_trained_positions(m) for m in missions])
    poses = common_poses([load_poses(m / "eval" / "heldout_poses.json") for m in missions], trained, min_distance_m)
    if not poses:
        raise ValueError(f"no held-out pose lies {min_distance_m:g} m from every pose the missions trained on")
    scene, intr = scenes.pop(), intrinsics[0]
    say(f"{len(poses)} common held-out poses of {scene}: rendering the truth")
    truth = SimTruth(scene)
    gts = [truth.render(p, intr) for p in poses]
    c2ws = [cam2world_from_yaw_pitch(p.position_m, p.yaw_deg, p.pitch_deg) for p in poses]
    names = [m.parent.name if m.name == "mission" else m.name for m in missions]
    if len(set(names)) != len(names):
        names = [str(m) for m in missions]
    runs = {}
    for name, m in zip(names, missions):
        for arm in ARMS:
            if not (m / "runs" / arm).is_dir():
                continue
            model = load_run(m / "runs" / arm, "cpu")[0]
            ps = np.array([psnr(render_view(model, c, intr).rgb, g) for c, g in zip(c2ws, gts)])
            r = runs[f"{name}/{arm}"] = {**{f"psnr_{k}": round(v, 3) for k, v in quantiles(ps, (0.1, 0.25)).items()},
                                         "psnr_mean": round(float(ps.mean()), 3)}
            say(f"  {name}/{arm}: 10% {r['psnr_q10']:.2f} dB, mean {r['psnr_mean']:.2f} dB")
    return {"scene": scene, "poses": len(poses), "min_distance_m": min_distance_m, "runs": runs}
