"""The quality map: every candidate rendered with the current NeRF and scored by the evaluator.

The table (one row per candidate: lattice index, pose, probability, render path) is written to
``quality.json`` beside the renders, so a later stage — or an operator — reads it back without
rendering again.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from flynerf.shared.geometry import cam2world_from_yaw_pitch
from flynerf.shared.messages import CapturePose, Intrinsics

from .candidates import Candidates

__all__ = ["score_candidates", "load_quality"]


def score_candidates(model, scorer, cands: Candidates, intr: Intrinsics, out: Path, progress=None) -> np.ndarray:
    """Render and score every candidate; returns probabilities (N,) and writes ``out``."""
    from PIL import Image

    from flynerf.ground.nerf.render import render_view

    out = Path(out)
    (out / "renders").mkdir(parents=True, exist_ok=True)
    rows, images = [], []
    for i, pose in enumerate(cands.poses):
        view = render_view(model, cam2world_from_yaw_pitch(pose.position_m, pose.yaw_deg, pose.pitch_deg), intr)
        u8 = (np.clip(view.rgb, 0, 1) * 255 + 0.5).astype(np.uint8)
        name = f"renders/cand_{i:04d}.png"
        Image.fromarray(u8).save(out / name)
        images.append(u8)
        rows.append({"i": i, "index": [int(x) for x in cands.index[i]], "pose": pose.to_dict(), "render": name})
        if progress:
            progress(i + 1, len(cands))
    probs = scorer.score(np.stack(images)) if images else np.zeros(0)
    for r, p in zip(rows, probs):
        r["probability"] = float(p)
    (out / "quality.json").write_text(json.dumps({"shape": list(cands.shape), "rejected": cands.rejected,
                                                  "candidates": rows}, indent=1))
    return probs


def load_quality(path: Path) -> tuple[Candidates, np.ndarray]:
    body = json.loads(Path(path).read_text())
    rows = body["candidates"]
    poses = [CapturePose.from_dict(r["pose"], k) for k, r in enumerate(rows)]
    pos = np.array([p.position_m for p in poses], float).reshape(-1, 3)
    idx = np.array([r["index"] for r in rows], int).reshape(-1, 3)
    probs = np.array([r["probability"] for r in rows], float)
    return Candidates(pos, idx, tuple(body["shape"]), poses, body.get("rejected", {})), probs
