"""The quality map: every candidate rendered with the current NeRF and scored by the evaluator.

A candidate's **quality** is the evaluator's probability that its render is high quality,
blended — with ``coverage_weight`` w > 0 — with its view coverage (:mod:`.coverage`, the
fraction of its pixels that at least two training views saw): ``(1 - w) * p + w * coverage``.
w = 0 is the paper's map, the evaluator alone. The filter and the plan read the quality.

The table (one row per candidate: lattice index, pose, probability, coverage, quality, render
path) is written to ``quality.json`` beside the renders, so a later stage — or an operator —
reads it back without rendering again.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from flynerf.shared.geometry import cam2world_from_yaw_pitch
from flynerf.shared.messages import CapturePose, Intrinsics

from .candidates import Candidates
from .coverage import ViewCoverage

__all__ = ["score_candidates", "load_quality"]


def score_candidates(model, scorer, cands: Candidates, intr: Intrinsics, out: Path, progress=None,
                     coverage: ViewCoverage | None = None, coverage_weight: float = 0.0) -> np.ndarray:
    """Render and score every candidate; returns the quality (N,) and writes ``out``."""
    if not 0.0 <= coverage_weight <= 1.0:
        raise ValueError(f"coverage_weight must lie in [0, 1], got {coverage_weight}")
    if coverage_weight > 0 and coverage is None:
        raise ValueError("coverage_weight > 0 needs the training views' coverage (a ViewCoverage)")
    from PIL import Image

    from flynerf.ground.nerf.render import render_view

    out = Path(out)
    (out / "renders").mkdir(parents=True, exist_ok=True)
    rows, images, covered = [], [], []
    for i, pose in enumerate(cands.poses):
        c2w = cam2world_from_yaw_pitch(pose.position_m, pose.yaw_deg, pose.pitch_deg)
        view = render_view(model, c2w, intr)
        if coverage is not None:
            covered.append(coverage.fraction(c2w, intr, view.depth))
        u8 = (np.clip(view.rgb, 0, 1) * 255 + 0.5).astype(np.uint8)
        name = f"renders/cand_{i:04d}.png"
        Image.fromarray(u8).save(out / name)
        images.append(u8)
        rows.append({"i": i, "index": [int(x) for x in cands.index[i]], "pose": pose.to_dict(), "render": name})
        if progress:
            progress(i + 1, len(cands))
    probs = scorer.score(np.stack(images)) if images else np.zeros(0)
    quality = probs if coverage is None else (1 - coverage_weight) * probs + coverage_weight * np.array(covered)
    for k, r in enumerate(rows):
        r["probability"] = float(probs[k])
        if coverage is not None:
            r["coverage"] = float(covered[k])
        r["quality"] = float(quality[k])
    (out / "quality.json").write_text(json.dumps({"shape": list(cands.shape), "rejected": cands.rejected,
                                                  "coverage_weight": coverage_weight, "candidates": rows}, indent=1))
    return np.asarray(quality, float)


def load_quality(path: Path) -> tuple[Candidates, np.ndarray]:
    """The candidates and their quality (the evaluator's probability in maps written before
    quality blended in coverage)."""
    body = json.loads(Path(path).read_text())
    rows = body["candidates"]
    poses = [CapturePose.from_dict(r["pose"], k) for k, r in enumerate(rows)]
    pos = np.array([p.position_m for p in poses], float).reshape(-1, 3)
    idx = np.array([r["index"] for r in rows], int).reshape(-1, 3)
    probs = np.array([r.get("quality", r["probability"]) for r in rows], float)
    return Candidates(pos, idx, tuple(body["shape"]), poses, body.get("rejected", {})), probs
