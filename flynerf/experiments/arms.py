"""The comparison arms of a simulated mission: as many extra images as the plan captured, at
random candidates, by farthest-point coverage, or — the oracle — where the same filter and
selection put them on the *true* quality map; each trained as flight II is (from flight I's
model, the same step budget: :meth:`Mission.train_arm`)."""

from __future__ import annotations

import json

import numpy as np
from PIL import Image
from scipy.stats import spearmanr

from flynerf.ground.metrics import psnr, ssim
from flynerf.ground.mission import Mission
from flynerf.ground.planner import Plan, farthest_point, low_regions, select
from flynerf.shared.files import write_json
from flynerf.sim.groundtruth import SimTruth

__all__ = ["truth_quality", "matched_at_db", "oracle_map", "arm_selection", "train_baseline"]


def truth_quality(psnr_db, threshold: float = 0.7, at_db: float = 20.0, scale_db: float = 2.0) -> np.ndarray:
    """A quality in (0, 1) from renders' true PSNR, for the oracle arm (``ExperimentConfig.oracle_baseline``):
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


def oracle_map(m: Mission, truth: SimTruth, at_db: float | None) -> dict:
    """The true quality map: every candidate's flight-I render, as the quality map stored it,
    against the ground truth, through :func:`truth_quality` with its threshold at ``at_db``
    (None: where as many candidates fall under it as the map has under its own);
    ``quality/oracle.json``."""
    qmap = m.quality()
    intr = m.intrinsics()
    rows = []
    for i, (pose, render) in enumerate(zip(qmap.candidates.poses, qmap.renders)):
        image = np.asarray(Image.open(m.out / "quality" / render).convert("RGB"), np.float32) / 255.0
        gt = truth.render(pose, intr)
        rows.append({"i": i, "psnr": round(psnr(image, gt), 4), "ssim": round(ssim(image, gt), 5)})
    true_psnr = np.array([r["psnr"] for r in rows], float)
    threshold = m.cfg.threshold
    low_in_map = int((qmap.quality < threshold).sum())
    if at_db is None:  # as many low as the map has
        at_db = matched_at_db(true_psnr, low_in_map) if len(rows) else 20.0
    q = truth_quality(true_psnr, threshold, at_db=at_db)
    for r, v in zip(rows, q):
        r["quality"] = float(v)
    write_json(m.out / "quality" / "oracle.json", {"rule": "truth_quality(psnr, threshold, at_db)", "at_db": at_db,
                                                  "candidates": rows})
    rho = spearmanr(qmap.quality, true_psnr).statistic if len(rows) > 2 else float("nan")
    return {"candidates": len(rows), "low": int((q < threshold).sum()), "low_in_map": low_in_map,
            "at_db": round(float(at_db), 3), "map_spearman_psnr": round(float(rho), 3),
            "psnr_q10": round(float(np.quantile(true_psnr, 0.1)), 3) if len(rows) else None}


def arm_selection(m: Mission, kind: str) -> list[int]:
    """Candidate indices of an arm, among those a leg from the drone reaches (as the plan's
    are): as many as the plan captures, at random, by farthest-point coverage of the candidate
    set (seeded away from the survey), or chosen as the plan's were from the true quality map
    (``oracle``; at most as many: its filter may keep fewer low candidates)."""
    c = m.cfg
    n = m.records["plan"]["captures"]
    cands = m.quality().candidates
    reach = Plan.load(m.out).reachable
    pool = np.flatnonzero(reach)  # the candidates the plan could choose from: a leg from the drone reaches them
    n = min(n, len(pool))
    survey = m.captured_positions([c.survey_flight])
    if kind == "random":
        return [int(i) for i in np.random.default_rng(c.seed + 1).choice(pool, size=n, replace=False)]
    if kind == "farthest":
        return [int(pool[k]) for k in farthest_point(cands.positions[pool], n, survey)]
    if kind == "oracle":
        q = np.array([r["quality"] for r in json.loads((m.out / "quality" / "oracle.json").read_text())["candidates"]])
        region = np.where(reach, low_regions(cands, q, c).region, 0)
        return select(q, region, cands.positions, n, survey, c, allowed=reach)
    raise ValueError(f"unknown arm {kind!r}")


def train_baseline(m: Mission, truth: SimTruth, kind: str) -> dict:
    """Stage ``baseline_<kind>``: the arm's extra images rendered by the sim camera, then
    trained from flight I's model as flight II is."""
    def prepare():
        sel = arm_selection(m, kind)
        folder = None
        if sel:  # (the oracle's true map may hold no low region)
            cands = m.quality().candidates
            folder = m.out / "baselines" / kind
            truth.capture_dataset([cands.poses[i] for i in sel], m.intrinsics(), folder)
        return m.training_set(kind, [m.cfg.survey_flight], extra=folder), {"extra_images": len(sel), "candidates": sel}

    return m.train_arm(f"baseline_{kind}", kind, prepare)
