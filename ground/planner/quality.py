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
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from flynerf.shared.files import write_json
from flynerf.shared.geometry import cam2world_from_yaw_pitch
from flynerf.shared.messages import Intrinsics

from .candidates import Candidates
from .coverage import ViewCoverage

__all__ = ["QualityMap", "score_candidates"]


@dataclass(frozen=True)
class QualityMap:
    """Every candidate's evaluator probability, view coverage (None: not computed) and quality,
    and its render's path under the map's folder; on disk, ``quality.json`` there."""

    candidates: Candidates
    probability: np.ndarray  #: (N,) the evaluator's
    quality: np.ndarray  #: (N,) what the filter and the plan read
    renders: tuple[str, ...]  #: (N,) paths relative to the map's folder
    coverage: np.ndarray | None = None  #: (N,) fraction of the render two training views saw
    coverage_weight: float = 0.0

    FILE = "quality.json"

    def __len__(self) -> int:
        return len(self.quality)

    def save(self, root: Path) -> Path:
        c = self.candidates
        rows = []
        for i, pose in enumerate(c.poses):
            r = {"i": i, "index": [int(x) for x in c.index[i]], "pose": pose.to_dict(), "render": self.renders[i],
                 "probability": float(self.probability[i])}
            if self.coverage is not None:
                r["coverage"] = float(self.coverage[i])
            rows.append({**r, "quality": float(self.quality[i])})
        return write_json(Path(root) / self.FILE, {"shape": list(c.shape), "rejected": c.rejected,
                                                   "coverage_weight": self.coverage_weight, "candidates": rows})

    @classmethod
    def load(cls, root: Path) -> "QualityMap":
        """(Maps written before quality blended in coverage: the quality is the probability.)"""
        body = json.loads((Path(root) / cls.FILE).read_text())
        rows = body["candidates"]
        cands = Candidates.from_rows([r["pose"] for r in rows], [r["index"] for r in rows], body["shape"],
                                     body.get("rejected", {}))
        prob = np.array([r["probability"] for r in rows], float)
        cov = np.array([r["coverage"] for r in rows], float) if rows and all("coverage" in r for r in rows) else None
        return cls(cands, prob, np.array([r.get("quality", r["probability"]) for r in rows], float),
                   tuple(r["render"] for r in rows), cov, float(body.get("coverage_weight", 0.0)))


def score_candidates(model, scorer, cands: Candidates, intr: Intrinsics, out: Path, progress=None,
                     coverage: ViewCoverage | None = None, coverage_weight: float = 0.0,
                     references=None) -> QualityMap:
    """Render and score every candidate (the renders go to ``out/renders``); returns the map.
    An evaluator that takes evidence (``scorer.needs_evidence``) needs the training views as
    ``references`` (:class:`~flynerf.ground.evaluator.evidence.ReferenceViews`): each render is
    scored beside its evidence maps."""
    if scorer.needs_evidence and references is None:
        raise ValueError("this evaluator takes evidence maps: the quality map needs the training views as references")
    if not 0.0 <= coverage_weight <= 1.0:
        raise ValueError(f"coverage_weight must lie in [0, 1], got {coverage_weight}")
    if coverage_weight > 0 and coverage is None:
        raise ValueError("coverage_weight > 0 needs the training views' coverage (a ViewCoverage)")
    from flynerf.ground.nerf.render import render_view  # the NeRF engine only when a map is made

    out = Path(out)
    (out / "renders").mkdir(parents=True, exist_ok=True)
    names, images, covered, stacks = [], [], [], []
    for i, pose in enumerate(cands.poses):
        c2w = cam2world_from_yaw_pitch(pose.position_m, pose.yaw_deg, pose.pitch_deg)
        view = render_view(model, c2w, intr)
        if coverage is not None:
            covered.append(coverage.fraction(c2w, intr, view.depth))
        if scorer.needs_evidence:
            stacks.append(references.evidence(c2w, intr, view.rgb, view.depth, view.acc).stack())
        u8 = (np.clip(view.rgb, 0, 1) * 255 + 0.5).astype(np.uint8)
        names.append(f"renders/cand_{i:04d}.png")
        Image.fromarray(u8).save(out / names[-1])
        images.append(u8)
        if progress:
            progress(i + 1, len(cands))
    if not images:
        probs = np.zeros(0)
    elif scorer.needs_evidence:
        from flynerf.ground.evaluator.evidence import model_input

        probs = scorer.score(model_input(np.stack(images), np.stack(stacks)))
    else:
        probs = scorer.score(np.stack(images))
    cov = np.array(covered) if coverage is not None else None
    quality = probs if cov is None else (1 - coverage_weight) * probs + coverage_weight * cov  # (in probs' dtype)
    qmap = QualityMap(cands, np.asarray(probs, float), np.asarray(quality, float), tuple(names), cov, coverage_weight)
    qmap.save(out)
    return qmap
