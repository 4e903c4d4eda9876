"""``flynerf bench evaluator``: the shipped ONNX evaluator on scenes it never saw in training.

The held-out scenes are the ones its model card names. Their renders come from ``--data``
(a folder made by ``flynerf evaluator dataset``, with ``--heldout`` for the simulator's test
scenes: every render of those scenes it holds) or from a cache folder, one per kind of sky. The
cache holds ``--nerfs-per-scene`` NeRFs of varied quality a scene (4 by default), trained with
the open sky, far ground and box share the card says the model's were; the ones it lacks are
trained first, about two minutes a NeRF on a 2-core CPU. ``--nerfs-per-scene`` with ``--data``
judges that folder's share of the same plan, generated where it lacks it.
Scoring speed is onnxruntime batch scoring including preprocessing, best of three passes.
``label_ceiling`` is what the held-out labels allow a scorer that never sees the ground truth:
the accuracy and ROC AUC of one that knew each render's PSNR and SSIM up to Gaussian errors
(see :func:`flynerf.ground.evaluator.labels.label_ceiling`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

# Each command imports what it runs inside itself (torch, onnxruntime, Zenoh, MAVSDK, the simulator):
# ``--help`` and every other command load none of it.

__all__ = ["main"]

#: held-out NeRFs a scene the benchmark judges on by default
NERFS_PER_SCENE = 4

#: (PSNR dB, SSIM) errors at which ``label_ceiling`` is reported
CEILING_SIGMAS = ((0.5, 0.02), (1.0, 0.03), (2.0, 0.07))


#: the simple signals compared with the models: a row's ``signals`` key, and the sign that makes
#: a larger value a better render
SIGNALS = {"coverage": ("coverage", 1.0), "reprojection_error": ("err", -1.0),
           "nearest_distance": ("nearest_m", -1.0), "nearest_angle": ("nearest_deg", -1.0)}


def _model_figures(scorer, root: Path, rows: list[dict], y, psnrs) -> tuple[dict, np.ndarray]:
    """A model's figures on the rows, and its scores; ``scored_per_s`` is onnxruntime batch
    scoring with preprocessing, best of three passes (the evidence maps already made)."""
    from flynerf.ground.evaluator.cli import _load_inputs, metrics

    x = _load_inputs(root, rows, scorer.prep)
    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        score = scorer.score(x)
        best = min(best, time.perf_counter() - t)
    m = metrics(score, y, psnrs)
    return {"accuracy": m["accuracy"], "roc_auc": m["roc_auc"], "spearman_psnr": m["spearman_psnr"], "ece": m["ece"],
            "ece_if_calibrated": m["ece_if_calibrated"], "scored_per_s": round(len(rows) / best, 1),
            "confusion": m["confusion"]}, score


def _other_models(shipped: Path, paper: Path | None):
    """(kind, Scorer) of the package's other models than ``shipped``: the paper's CNN."""
    from flynerf.ground.evaluator.onnx_io import Scorer, model_path

    paper = paper or model_path("paper")
    if paper.is_file() and paper.resolve() != shipped.resolve():
        yield "paper", Scorer(paper)


def _rank_figures(x, y, psnrs) -> dict:
    from scipy.stats import spearmanr

    from flynerf.ground.evaluator.labels import roc_auc

    return {"roc_auc": round(roc_auc(x, y), 4), "spearman_psnr": round(float(spearmanr(x, psnrs).statistic), 4)}


def _calibrated_figures(x, y, scenes) -> dict:
    """A signal's accuracy and ECE once made a probability by a logistic fit on the *other*
    held-out scenes (leave one scene out: no render is scored by a fit that saw its scene)."""
    from flynerf.ground.evaluator.cli import ece
    from flynerf.ground.evaluator.labels import platt

    p = np.full(len(x), np.nan)
    for s in np.unique(scenes):
        mine = scenes == s
        if len(np.unique(y[~mine])) < 2:
            continue
        a, b = platt(x[~mine], y[~mine])
        p[mine] = 1 / (1 + np.exp(-(a * x[mine] + b)))
    ok = np.isfinite(p)
    if not ok.any():
        return {"accuracy": None, "ece": None}
    return {"accuracy": round(float(((p[ok] >= 0.5) == (y[ok] == 1)).mean()), 4), "ece": round(ece(p[ok], y[ok]), 4)}


#: the mission's blend of a probability with view coverage, at these weights (MissionConfig.coverage_weight)
BLEND_WEIGHTS = (0.0, 0.25, 0.5, 0.75, 1.0)


def _mission_coverage(refs):
    """The view coverage of a run's references, as the mission counts it (its default angle)."""
    from flynerf.ground.mission import MissionConfig
    from flynerf.ground.planner.coverage import CoverageConfig, ViewCoverage

    return ViewCoverage(refs.coverage.cams, refs.coverage.intrinsics, refs.coverage.depths,
                        CoverageConfig(max_angle_deg=MissionConfig().coverage_max_angle_deg))


def mission_figures(mission: Path, scorers: dict) -> dict:
    """How each scorer and signal ranks the renders of a mission's flight-I NeRF at its held-out
    and candidate poses (a folder of ``flynerf experiment mission`` or ``flynerf demo``, whose
    ``eval/`` holds their true PSNR and SSIM): Spearman with the PSNR and ROC AUC of the label,
    the references the survey's own images, and the mission's blends of each model with view
    coverage."""
    from scipy.stats import spearmanr

    from flynerf.ground.evaluator.labels import LabelRule, roc_auc
    from flynerf.ground.evaluator.runscore import render_evidence, run_references, score_inputs
    from flynerf.ground.nerf.data import cameras_from_transforms
    from flynerf.ground.nerf.runfolder import load_run
    from flynerf.shared.geometry import cam2world_from_yaw_pitch
    from flynerf.shared.survey import load_poses

    mission = Path(mission)
    model, body = load_run(mission / "runs" / "I")
    refs = run_references(model, body, mission / "train" / "I")
    k = cameras_from_transforms(mission / "train" / "I" / "transforms.json")[0][1]
    cov = _mission_coverage(refs)
    cams, truth = [], []
    for poses, views in (("heldout_poses.json", "views_heldout_I.json"), ("candidate_poses.json", "views_candidates_I.json")):
        ps = load_poses(mission / "eval" / poses)
        vs = json.loads((mission / "eval" / views).read_text())
        if len(ps) != len(vs):
            raise ValueError(f"{mission}/eval: {len(ps)} poses in {poses}, {len(vs)} views in {views}")
        cams += [(cam2world_from_yaw_pitch(q.position_m, q.yaw_deg, q.pitch_deg), k) for q in ps]
        truth += vs
    width = max(s.prep.size[1] for s in scorers.values())
    rgbs, stacks, signals = render_evidence(model, cams, refs, width, coverage=cov)
    psnrs = np.array([v["psnr"] for v in truth])
    y = np.array([LabelRule()(v["psnr"], v["ssim"]) for v in truth])
    scores = {name: score_inputs(sc, rgbs, stacks) for name, sc in scorers.items()}
    vc = np.array([sg["view_coverage"] for sg in signals])
    for name in list(scores):
        for w in BLEND_WEIGHTS[1:-1]:
            scores[f"{name}+coverage{w:g}"] = (1 - w) * scores[name] + w * vc
    scores["view_coverage"] = vc
    for name, (key, sign) in SIGNALS.items():
        scores[name] = sign * np.array([sg[key] for sg in signals])
    figs = {n: {"spearman_psnr": round(float(spearmanr(x, psnrs).statistic), 4), "roc_auc": round(roc_auc(x, y), 4)}
            for n, x in scores.items()}
    out = {"mission": str(mission), "n": len(truth), "low": int((y == 0).sum()), "figures": figs}
    if (mission / "quality" / "oracle.json").is_file():
        out["lattice"] = lattice_figures(mission, scorers, width)
    return out


#: the spatial filter's ``max_jump`` values the lattice figures also try (1: no jump rule)
JUMPS = (0.4, 0.6, 0.8, 1.0)


def blend_figures(prob, coverage, true_psnr, labels, cands, cfg) -> dict:
    """A probability map blended with view coverage at each of :data:`BLEND_WEIGHTS`, judged on
    every candidate of a mission's lattice against the truth: Spearman with the true PSNR, ROC
    AUC of the true label, and what the mission's spatial filter (``cfg``'s threshold,
    ``max_jump`` and ``min_region``) makes of it — a map the filter calls all abrupt plans
    nothing — with how many of the candidates it keeps are truly low (``kept_truly_low``, of
    ``truly_low``), and the same at the larger jumps of :data:`JUMPS` (1: no jump rule)."""
    import dataclasses

    from scipy.stats import spearmanr

    from flynerf.ground.evaluator.labels import roc_auc
    from flynerf.ground.planner.plan import low_regions

    truly_low = np.asarray(labels) == 0

    def kept(q, c):
        low = low_regions(cands, q, c)
        return {**low.summary(), "kept_truly_low": int((low.low & truly_low).sum())}

    out = {}
    for w in BLEND_WEIGHTS:
        q = (1 - w) * np.asarray(prob, float) + w * np.asarray(coverage, float)
        rho = round(float(spearmanr(q, true_psnr).statistic), 4) if np.ptp(q) > 0 else None  # (flat: no ranking)
        at = {j: kept(q, dataclasses.replace(cfg, max_jump=j)) for j in {cfg.max_jump, *JUMPS}}  # each filter once
        by_jump = {f"{j:g}": {k: at[j][k] for k in ("low_kept", "kept_truly_low", "regions")} for j in JUMPS}
        out[f"{w:g}"] = {"spearman_psnr": rho, "roc_auc": round(roc_auc(q, labels), 4), **at[cfg.max_jump],
                         "truly_low": int(truly_low.sum()), "by_max_jump": by_jump}
    return out


def lattice_mean(figures: list[dict]) -> dict:
    """:func:`blend_figures` of several missions (one dict of scorers each) summed up: per
    scorer and weight, the mean Spearman and ROC AUC and the missions where the filter kept no
    region (``no_region``: the mission would plan nothing)."""
    def mean(name, w, key):
        v = [f[name][w][key] for f in figures if f[name][w][key] is not None]
        return round(float(np.mean(v)), 4) if v else None

    return {name: {w: {"spearman_psnr": mean(name, w, "spearman_psnr"), "roc_auc": mean(name, w, "roc_auc"),
                       "no_region": sum(f[name][w]["regions"] == 0 for f in figures)} for w in figures[0][name]}
            for name in figures[0]}


def lattice_figures(mission: Path, scorers: dict, width: int) -> dict:
    """Each scorer's quality map of every candidate of a mission's lattice, as the mission made
    it (rendered from the NeRF it planned from, its survey's images the references), against
    the oracle arm's truth (``quality/oracle.json``): :func:`blend_figures` of each scorer
    (weight 1 is view coverage alone)."""
    from flynerf.ground.evaluator.labels import LabelRule
    from flynerf.ground.evaluator.runscore import dataset_references, render_evidence, score_inputs
    from flynerf.ground.mission import MissionConfig
    from flynerf.ground.nerf.data import cameras_from_transforms
    from flynerf.ground.nerf.runfolder import load_run
    from flynerf.ground.planner.quality import QualityMap
    from flynerf.shared.geometry import cam2world_from_yaw_pitch

    plan_model = json.loads((mission / "stages" / "flight_I.json").read_text()).get("plan_model", "I") \
        if (mission / "stages" / "flight_I.json").is_file() else "I"
    model, _ = load_run(mission / "runs" / plan_model)
    refs = dataset_references(model, mission / "train" / "I")  # as the mission's map: every image of flight I
    coverage = _mission_coverage(refs)
    qmap = QualityMap.load(mission / "quality")
    truth = json.loads((mission / "quality" / "oracle.json").read_text())["candidates"]
    if len(truth) != len(qmap):
        raise ValueError(f"{mission}/quality: {len(qmap)} candidates in the map, {len(truth)} in oracle.json")
    k = cameras_from_transforms(mission / "train" / "I" / "transforms.json")[0][1]
    cams = [(cam2world_from_yaw_pitch(q.position_m, q.yaw_deg, q.pitch_deg), k) for q in qmap.candidates.poses]
    rgbs, stacks, signals = render_evidence(model, cams, refs, width, coverage=coverage)
    vc = np.array([sg["view_coverage"] for sg in signals])
    true_psnr = np.array([r["psnr"] for r in truth], float)
    labels = np.array([LabelRule()(r["psnr"], r["ssim"]) for r in truth])
    figs = {name: blend_figures(score_inputs(sc, rgbs, stacks), vc, true_psnr, labels, qmap.candidates,
                                MissionConfig())
            for name, sc in scorers.items()}
    return {"plan_model": plan_model, "n": len(truth), "low": int((labels == 0).sum()), "figures": figs}


def heldout_plan(card: dict, nerfs_per_scene: int) -> list:
    """The held-out NeRFs a model is judged on: ``nerfs_per_scene`` a scene of the test scenes its
    card names, trained with the open sky, far ground, sky profile and box share the card says
    its training NeRFs had. The plan for N is part of the plan for any larger N, so a cache grows."""
    from flynerf.ground.evaluator.dataset import plan_heldout_variants, plan_variants
    from flynerf.sim.world import SPLITS

    scenes = card["test_scenes"]
    if set(scenes) <= set(SPLITS["test"]):  # the same set 'flynerf evaluator dataset --heldout N' makes
        variants = plan_heldout_variants([s for s in SPLITS["test"] if s in scenes], nerfs_per_scene)
    else:
        variants = plan_variants(scenes, nerfs_per_scene * len(scenes), seed=4242)
    sky, share, profile = card.get("open_sky_margin_deg"), _share(card), _profile(card)
    if sky is not None:
        variants = [dataclasses.replace(v, open_sky_margin_deg=sky, far_ground_m=card.get("far_ground_m")) for v in variants]
    if share is not None:
        variants = [dataclasses.replace(v, inner_share=share) for v in variants]
    if profile:
        variants = [dataclasses.replace(v, sky_profile=profile) for v in variants]
    return variants


def _share(card: dict) -> float | None:
    share = card.get("inner_share")  # None (not recorded, or mixed): the engine's default
    return None if share == 0.5 else share


def _profile(card: dict) -> int | None:
    return card.get("sky_profile") if card.get("open_sky_margin_deg") is not None else None  # part of the open sky


def default_cache(card: dict) -> Path:
    """The cache folder of the held-out renders for a model of this card: one per kind of sky."""
    sky, ground, share, profile = card.get("open_sky_margin_deg"), card.get("far_ground_m"), _share(card), _profile(card)
    return Path.home() / ".cache" / "flynerf" / ("evaluator-heldout" + (f"-o{sky:g}" if sky is not None else "")
                                                + (f"-f{ground:g}" if sky is not None and ground is not None else "")
                                                + (f"-i{share:g}" if share is not None else "")
                                                + (f"-k{profile}" if profile else ""))


def heldout_rows(data: Path, planned: list, progress=print) -> list[dict]:
    """The rows of the ``planned`` NeRFs in ``data``, the ones it lacks trained first (about two
    minutes a NeRF on a 2-core CPU); rows of other NeRFs there are left out."""
    from flynerf.ground.evaluator.dataset import generate, load_rows, pending

    todo = pending(data, planned)
    if todo:
        progress(f"{data}: generating {len(todo)} of the {len(planned)} held-out NeRFs (once)")
        generate(data, planned, progress=progress)
    names = {v.name for v in planned}
    return [r for r in load_rows(data) if r["nerf"] in names and not r.get("truth")]


def main(argv: list[str]) -> int:
    from flynerf.ground.evaluator import Scorer, default_model_path
    from flynerf.ground.evaluator.cli import ci95_by_nerf
    from flynerf.ground.evaluator.dataset import load_rows
    from flynerf.ground.evaluator.labels import label_ceiling

    p = argparse.ArgumentParser(prog="flynerf bench evaluator", description=__doc__.split("\n\n")[0])
    p.add_argument("--model", type=Path, default=None, help="ONNX model (default: the shipped one)")
    p.add_argument("--paper-model", type=Path, default=None,
                   help="the paper's CNN to compare with (default: the package's, models/paper/)")
    p.add_argument("--data", type=Path, default=None,
                   help="held-out renders (default: a cache folder, generated once; one per kind of sky)")
    p.add_argument("--nerfs-per-scene", type=int, default=None, metavar="N",
                   help=f"judge on N held-out NeRFs a scene, generating the ones the folder lacks (default: {NERFS_PER_SCENE} "
                        "in the cache; every render --data holds)")
    p.add_argument("--missions", type=Path, nargs="+", default=None, metavar="DIR",
                   help="also: mission folders (with eval/, runs/I, train/I): how each model and signal ranks their "
                        "flight-I renders at the held-out and candidate poses, and the blends with view coverage; "
                        "where the oracle arm ran, the same on every candidate and what the filter keeps ('lattice')")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    path = a.model or default_model_path()
    card = json.loads((path.parent / "model.json").read_text()) if (path.parent / "model.json").is_file() else {}
    test_scenes = card.get("test_scenes")
    if not test_scenes:
        raise SystemExit(f"flynerf bench evaluator: {path.parent}/model.json names no held-out scenes")
    if a.nerfs_per_scene is not None and a.nerfs_per_scene < 1:
        raise SystemExit(f"flynerf bench evaluator: --nerfs-per-scene must be 1 or more, not {a.nerfs_per_scene}")
    planned = heldout_plan(card, a.nerfs_per_scene or NERFS_PER_SCENE)
    data = a.data or default_cache(card)
    rows = [] if a.data is None or a.nerfs_per_scene is not None else [
        r for r in (load_rows(data) if data.is_dir() else []) if r["scene"] in test_scenes and not r.get("truth")]
    if not rows:  # the cache, a count asked for, or a folder with none of these scenes: the planned NeRFs
        rows = heldout_rows(data, planned, progress=lambda m: print(m, file=sys.stderr, flush=True))
    y = np.array([r["label"] for r in rows])
    psnrs = np.array([r["psnr"] for r in rows])
    scorer = Scorer(path)
    out, score = _model_figures(scorer, data, rows, y, psnrs)
    import onnx

    out = {**out, "n_test": len(rows), "n_test_scenes": len(test_scenes), "test_scenes": test_scenes,
           "kind": "evidence" if scorer.needs_evidence else "paper",
           "params": sum(int(np.prod(t.dims)) for t in onnx.load(str(path)).graph.initializer),
           "model_mb": round(path.stat().st_size / 1e6, 2), "low_fraction": round(float((y == 0).mean()), 3),
           "ci95_by_nerf": ci95_by_nerf(score, y, psnrs, [r["nerf"] for r in rows])}
    if any("evidence_ms" in r for r in rows):  # the evidence maps' own cost, measured as the dataset made them
        out["evidence_ms_per_view"] = round(float(np.median([r["evidence_ms"] for r in rows if "evidence_ms" in r])), 1)
    compared = {}
    for kind, other in _other_models(path, a.paper_model):
        if other.needs_evidence and not all("evidence" in r for r in rows):
            compared[kind] = "not scored: the held-out renders have no evidence maps"
            continue
        compared[kind] = _model_figures(other, data, rows, y, psnrs)[0]
    if all("signals" in r for r in rows):
        scenes = np.array([r["scene"] for r in rows])
        for name, (key, sign) in SIGNALS.items():
            x = sign * np.array([r["signals"][key] for r in rows], float)
            compared[name] = {**_rank_figures(x, y, psnrs), **_calibrated_figures(x, y, scenes)}
    else:
        compared["signals"] = "not measured: the held-out renders were made before the dataset recorded evidence"
    out["compared"] = compared
    simple = [v for k, v in compared.items() if k in SIGNALS and isinstance(v, dict)]
    if simple:  # the bar: the shipped model above every simple signal, in ranking and in correlation
        out["beats_simple_signals"] = all(out["roc_auc"] > v["roc_auc"] and out["spearman_psnr"] > v["spearman_psnr"]
                                          for v in simple)
    if a.missions:
        scorers = {out["kind"]: scorer, **{kind: other for kind, other in _other_models(path, a.paper_model)}}
        per = [mission_figures(m, scorers) for m in a.missions]
        names = list(per[0]["figures"])
        out["missions"] = {"per_mission": per, "mean": {
            n: {f: round(float(np.nanmean([m["figures"][n][f] for m in per])), 4) for f in ("spearman_psnr", "roc_auc")}
            for n in names}}
        lat = [m["lattice"] for m in per if "lattice" in m]
        if lat:
            out["missions"]["lattice_mean"] = lattice_mean([m["figures"] for m in lat])
    # what these labels allow a scorer without the reference: one that knew PSNR and SSIM this well
    out["label_ceiling"] = [label_ceiling([r["psnr"] for r in rows], [r["ssim"] for r in rows], sd, ss)
                            for sd, ss in CEILING_SIGMAS]
    wrong = np.argsort(-np.abs(score - y))[:5]
    out["worst_errors"] = [{"path": rows[i]["path"], "label": int(y[i]), "score": round(float(score[i]), 3),
                            "psnr": rows[i]["psnr"], "ssim": rows[i]["ssim"]} for i in wrong if (score[i] >= 0.5) != y[i]]
    print(json.dumps(out), flush=True)
    return 0
