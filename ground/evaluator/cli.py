"""``flynerf evaluator dataset | train | export | score``."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

# Each command imports what it runs inside itself (torch, onnxruntime, Zenoh, MAVSDK, the simulator):
# ``--help`` and every other command load none of it.

__all__ = ["main"]


def _load_images(root: Path, rows: list[dict]) -> np.ndarray:
    from PIL import Image

    return np.stack([np.asarray(Image.open(root / r["path"]).convert("RGB")) for r in rows])


def _load_inputs(root: Path, rows: list[dict], prep) -> np.ndarray:
    """What a model of ``prep`` scores for dataset rows: the renders, or the renders and their
    evidence maps (:func:`~flynerf.ground.evaluator.evidence.model_input`)."""
    if not prep.needs_evidence:
        return _load_images(root, rows)
    from PIL import Image

    from .evidence import model_input

    _check_evidence(root, rows)
    stacks = np.stack([np.asarray(Image.open(root / r["evidence"])) for r in rows])
    return model_input(_load_images(root, rows), stacks)


def _check_evidence(root: Path, rows: list[dict]) -> None:
    missing = [r["path"] for r in rows if "evidence" not in r]
    if missing:
        raise SystemExit(f"{root}: {len(missing)} renders have no evidence maps (first: {missing[0]}), made before "
                         f"the dataset wrote them: make the dataset again ('flynerf evaluator dataset')")


def ece(p: np.ndarray, y: np.ndarray, bins: int = 10) -> float:
    """Expected calibration error: over ``bins`` equal-width bins of the score, the mean gap
    between the score and the share actually high, weighted by the bin's renders."""
    p, y = np.asarray(p, float), np.asarray(y, float)
    idx = np.minimum((p * bins).astype(int), bins - 1)
    return float(sum(abs(p[idx == b].mean() - y[idx == b].mean()) * (idx == b).sum() for b in range(bins)
                     if (idx == b).any()) / len(p))


def ece_if_calibrated(p: np.ndarray, bins: int = 10, draws: int = 200, seed: int = 0) -> float:
    """The expected calibration error that a perfectly calibrated scorer with the scores ``p``
    would still read on this many renders (each render's label drawn high with chance ``p``,
    the mean over ``draws`` seeded draws): the floor that sampling alone puts under :func:`ece`.
    It is higher where scores sit mid-range than where they sit near 0 or 1."""
    p = np.asarray(p, float)
    rng = np.random.default_rng(seed)
    return float(np.mean([ece(p, (rng.random(len(p)) < p).astype(float), bins) for _ in range(draws)]))


#: how 'flynerf evaluator train --calibrate-folds' calibrates by default (docs/experiments/evidence-evaluator.md)
FOLD_CALIBRATION = "pooled"


def cross_fold_ece(logits, labels, folds, how: str) -> float | None:
    """The ECE of a calibration (``how``: pooled or mixture) on scenes none of its curves saw: for
    each calibration fold, the curves fitted on the other folds' scores score that fold; one ECE
    over every fold's renders (None where a fold holds one class). The training side's measure
    of which calibration carries to new scenes, read without the held-out scenes."""
    from .labels import platt_curves, platt_curves_prob

    logits, labels, folds = np.asarray(logits, float), np.asarray(labels, float), np.asarray(folds)
    p = np.zeros(len(labels))
    for k in np.unique(folds):
        rest = folds != k
        try:
            curves = platt_curves(logits[rest], labels[rest], folds[rest] if how == "mixture" else None)
        except ValueError:  # a fold of one class: no curve of its own
            return None
        p[~rest] = platt_curves_prob(curves, logits[~rest])
    return ece(p, labels)


def ci95_by_nerf(p, y, psnrs, nerfs, draws: int = 1000, seed: int = 0) -> dict:
    """95% intervals of ROC AUC, Spearman with PSNR and ECE over a bootstrap of whole NeRFs (the
    test set's NeRFs drawn again with replacement, seeded): renders of one NeRF fail together,
    so the NeRFs, not the renders, are what another test set would draw anew. Draws that hold
    one class only are skipped. ECE read on a resample is biased upward (binning noise), so its
    interval says how far the figure moves with the NeRFs drawn, not where the true ECE lies."""
    from scipy.stats import spearmanr

    from .labels import roc_auc

    p, y, psnrs, nerfs = np.asarray(p, float), np.asarray(y), np.asarray(psnrs, float), np.asarray(nerfs)
    groups = [np.flatnonzero(nerfs == n) for n in np.unique(nerfs)]
    rng = np.random.default_rng(seed)
    got = {"roc_auc": [], "spearman_psnr": [], "ece": []}
    for _ in range(draws):
        i = np.concatenate([groups[g] for g in rng.integers(0, len(groups), len(groups))])
        if 0 < y[i].sum() < len(i):
            got["roc_auc"].append(roc_auc(p[i], y[i]))
            got["spearman_psnr"].append(spearmanr(p[i], psnrs[i]).statistic)
            got["ece"].append(ece(p[i], y[i]))
    return {"n_nerfs": len(groups), "draws": len(got["ece"]),
            **{k: [round(float(q), 4) for q in np.percentile(v, [2.5, 97.5])] if v else None for k, v in got.items()}}


def metrics(p: np.ndarray, y: np.ndarray, psnrs: np.ndarray) -> dict:
    """Accuracy, ROC AUC (Mann-Whitney), confusion matrix, a 5-bin reliability table, and the
    Spearman correlation of the score with PSNR."""
    from scipy.stats import spearmanr

    from .labels import roc_auc

    pred = (p >= 0.5).astype(int)
    pos, neg = y == 1, y == 0
    auc = roc_auc(p, y)
    bins = np.linspace(0, 1, 6)
    rel = []
    for lo, hi in zip(bins[:-1], bins[1:]):
        m = (p >= lo) & ((p < hi) | (hi == 1.0))
        if m.any():
            rel.append({"bin": [round(lo, 1), round(hi, 1)], "n": int(m.sum()), "mean_score": round(float(p[m].mean()), 3),
                        "frac_high": round(float(y[m].mean()), 3)})
    return {"accuracy": round(float((pred == y).mean()), 4), "roc_auc": round(auc, 4), "ece": round(ece(p, y), 4),
            "ece_if_calibrated": round(ece_if_calibrated(p), 4),
            "confusion": {"tn": int(((pred == 0) & neg).sum()), "fp": int(((pred == 1) & neg).sum()),
                          "fn": int(((pred == 0) & pos).sum()), "tp": int(((pred == 1) & pos).sum())},
            "reliability": rel, "spearman_psnr": round(float(spearmanr(p, psnrs).statistic), 4), "n": int(len(y))}


def cmd_dataset(argv) -> int:
    from flynerf.sim.world import SPLITS

    from .dataset import (NerfVariant, add_truth_rows, generate, plan_coverage_variants, plan_heldout_variants, plan_restyled_variants,
                          plan_variants)

    p = argparse.ArgumentParser(prog="flynerf evaluator dataset", description="renders of varied NeRFs, labelled")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--scenes", nargs="+", default=None, help="training scenes only (default: all of them); with "
                   "--heldout, test scenes (default: all of them)")
    p.add_argument("--heldout", type=int, default=0, metavar="NERFS_PER_SCENE",
                   help="instead: evaluation data on the simulator's test scenes, this many NeRFs per scene (half "
                        "sphere, half survey), for 'flynerf evaluator train --test-data'; never trained on")
    p.add_argument("--nerfs", type=int, default=32, help="NeRFs trained and rendered on a sphere band")
    p.add_argument("--coverage-nerfs", type=int, default=12,
                   help="NeRFs of the mission's survey, rendered where the mission's held-out poses are drawn")
    p.add_argument("--high-survey-nerfs", type=int, default=0,
                   help="more survey NeRFs, flown higher than the mission's survey (see --survey-alt-offsets); "
                        "10 were tried for the shipped model and measured no better on the held-out scene, so 0")
    p.add_argument("--survey-alt-offsets", type=float, nargs="+", default=[2.0, 3.0, 4.0, 6.0],
                   help="metres above the mission's survey altitude that the high surveys fly")
    p.add_argument("--restyled-nerfs", type=int, default=0,
                   help="more NeRFs of the training scenes with every surface and the sun drawn at random "
                        "(half sphere, half survey), so the data holds more looks than the scenes' own")
    p.add_argument("--open-sky", type=float, nargs="?", const=3.0, default=None, metavar="MARGIN_DEG",
                   help="train every NeRF with the open sky (sky from the horizon up, and MARGIN_DEG under it, "
                        "default 3), as the mission trains by default; off by default")
    p.add_argument("--far-ground", type=float, default=None, metavar="M",
                   help="with --open-sky: the ground farther than M metres from the scene's centre is the NeRF's "
                        "far-ground texture, as in the mission (its default: 40); off by default")
    p.add_argument("--inner-share", type=float, default=None, metavar="S",
                   help="the share of the contracted grid every NeRF's box of interest takes, as the mission's "
                        "nerf_inner_share (its default: 0.85); default: the engine's (0.5)")
    p.add_argument("--sky-profile", type=int, default=None, metavar="N",
                   help="with --open-sky: every NeRF learns a sky colour by elevation in N cells, as the mission's "
                        "nerf_sky_profile (its default: 8); default: none, the engine's")
    p.add_argument("--views-per-nerf", type=int, default=64)
    p.add_argument("--max-steps", type=int, default=1500)
    p.add_argument("--size", default="128x96")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--truth", action="store_true",
                   help="add ground-truth renders labelled high beside the NeRF renders (measured worse on the "
                        "held-out scene: accuracy 0.65 -> 0.53, ROC AUC 0.98 -> 0.95; off by default)")
    a = p.parse_args(argv)
    w, h = (int(x) for x in a.size.split("x"))
    say = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    as_asked = {**({"inner_share": a.inner_share} if a.inner_share is not None else {}),
                **({"sky_profile": a.sky_profile} if a.sky_profile is not None else {}),
                **({"far_ground_m": a.far_ground} if a.far_ground is not None else {}),
                **({"open_sky_margin_deg": a.open_sky} if a.open_sky is not None else {})}
    try:  # the recipe's own checks, once, before any NeRF is trained
        NerfVariant("recipe", 0, 1, 1, **as_asked)
    except ValueError as e:
        raise SystemExit(f"flynerf evaluator dataset: --open-sky / --far-ground / --inner-share / --sky-profile: {e}") from None

    def trained_as_asked(vs):  # the box share, open sky and far ground the flags ask for
        return [dataclasses.replace(v, **as_asked) for v in vs]

    if a.heldout:
        if a.truth:
            raise SystemExit("flynerf evaluator dataset: --truth is for training data, not with --heldout")
        try:
            variants = trained_as_asked(plan_heldout_variants(a.scenes, a.heldout, a.seed + 4242))
        except ValueError as e:
            raise SystemExit(f"flynerf evaluator dataset --heldout: {e}") from None
        print(generate(a.out, variants, a.views_per_nerf, (w, h), progress=say))
        return 0
    a.scenes = a.scenes or SPLITS["train"]
    variants = trained_as_asked(plan_variants(a.scenes, a.nerfs, a.seed, a.max_steps)
                                + plan_coverage_variants(a.scenes, a.coverage_nerfs, a.seed)
                                + plan_coverage_variants(a.scenes, a.high_survey_nerfs, a.seed, tuple(a.survey_alt_offsets))
                                + plan_restyled_variants(a.scenes, a.restyled_nerfs, a.seed, a.max_steps))
    manifest = generate(a.out, variants, a.views_per_nerf, (w, h), progress=say)
    if a.truth:
        add_truth_rows(a.out, (w, h), progress=say)
        manifest = generate(a.out, [], a.views_per_nerf, (w, h), progress=say)  # manifest with the truth rows
    print(manifest)
    return 0


def cmd_train(argv) -> int:
    import torch

    from .dataset import balanced, load_rows
    from .labels import platt_curves, platt_curves_prob, soft_label
    from .model import EvaluatorCNN, EvaluatorConfig, EvidenceCNN, EvidenceConfig, EvidenceEnsemble, count_params
    from .preprocess import Preprocess
    from .train import raw_logits, set_calibration, train_evaluator

    p = argparse.ArgumentParser(prog="flynerf evaluator train", description="train the CNN, split by scene")
    p.add_argument("data", type=Path)
    p.add_argument("--kind", choices=("paper", "evidence"), default="paper",
                   help="paper: the paper's CNN on the render alone; evidence: the small network on the render and "
                        "its evidence maps (reprojected training images), calibrated on --calibrate-scenes")
    p.add_argument("--balance", choices=("yes", "no"), default=None,
                   help="train on a 50/50 class balance (the paper's; default for --kind paper) or on every render "
                        "(default for --kind evidence, whose calibration then sees the classes as they come)")
    p.add_argument("--calibrate-scenes", nargs="+", default=None,
                   help="evidence: scenes of DATA kept out of fitting, on which its calibration is fitted (default: "
                        "the last two of DATA's training scenes)")
    p.add_argument("--calibrate-folds", type=int, default=None, metavar="K",
                   help="evidence: fit the network on every training scene, and its calibration on the scores of K "
                        "more networks, each fitted without a K-th of the scenes, on the scenes it left out (not "
                        "with --calibrate-scenes)")
    p.add_argument("--calibration", choices=("pooled", "mixture"), default=None,
                   help="evidence, with --calibrate-folds: one Platt curve fitted on every fold's scores (pooled), or "
                        "one a fold, their probabilities averaged (mixture: each fold is a draw of what unseen scenes "
                        f"do to the scores; default: {FOLD_CALIBRATION}); the report reads both out of fold")
    p.add_argument("--ensemble", type=int, default=1, metavar="M",
                   help="evidence: M networks fitted from M seeds, their logits averaged, shipped as one model and "
                        "calibrated as one (each calibration fold fits M too); the report adds each member's own "
                        "figures, calibrated alone (default: 1, one network)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--test-scenes", nargs="+", default=None,
                   help="held-out scenes of DATA (default: the last one; not with --test-data)")
    p.add_argument("--test-data", type=Path, default=None,
                   help="held-out renders from 'flynerf evaluator dataset --heldout' (the simulator's test scenes): "
                        "then every scene of DATA is trained on")
    p.add_argument("--test-nerfs", type=float, default=None, metavar="FRACTION",
                   help="a diagnostic, not a model to ship: hold out this fraction of DATA's NeRFs (seeded) and "
                        "train on the rest of the *same* scenes, to tell how much of the held-out scenes' "
                        "shortfall is their novelty (not with --test-scenes or --test-data)")
    p.add_argument("--test-renders", type=float, default=None, metavar="FRACTION",
                   help="the paper's protocol, not a model to ship: hold out this fraction of DATA's renders drawn at "
                        "random (seeded), NeRFs and scenes shared with the training renders")
    p.add_argument("--epochs", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--colour-jitter", type=float, default=0.0,
                   help="scale each training image's brightness and contrast by up to this fraction (e.g. 0.2)")
    p.add_argument("--shift", type=int, default=0, help="move each training image by up to this many pixels")
    p.add_argument("--weight-decay", type=float, default=0.0, help="Adam's L2 penalty on the weights")
    p.add_argument("--soft-labels", type=float, nargs=2, default=None, metavar=("SIGMA_DB", "SIGMA_SSIM"),
                   help="fit the chance that a render is high quality were its PSNR and SSIM known up to these "
                        "errors (e.g. 1.5 0.04) instead of its 0/1 label; calibration and metrics keep the label")
    a = p.parse_args(argv)
    if not 0 <= a.colour_jitter < 1 or a.shift < 0 or a.weight_decay < 0:
        raise SystemExit("flynerf evaluator train: --colour-jitter must be in [0, 1), --shift and --weight-decay "
                         "at least 0")
    if a.ensemble < 1 or (a.ensemble > 1 and a.kind != "evidence"):
        raise SystemExit(f"flynerf evaluator train: --ensemble takes at least 1 network, and more than 1 only with "
                         f"--kind evidence, got {a.ensemble} with --kind {a.kind}")
    if a.soft_labels is not None and not min(a.soft_labels) > 0:
        raise SystemExit(f"flynerf evaluator train: --soft-labels takes two positive sigmas (dB, SSIM), "
                         f"got {a.soft_labels[0]:g} {a.soft_labels[1]:g}")
    from flynerf.sim.world import check_split

    rows = load_rows(a.data)
    test_rows_of = lambda rs: [r for r in rs if not r.get("truth")]  # noqa: E731  (held-out: NeRF renders only)
    if not rows:
        raise SystemExit(f"flynerf evaluator train: no rows in {a.data}/rows")
    if a.kind == "evidence":  # before any split: what is missing is missing everywhere
        _check_evidence(a.data, rows)
    take = balanced if (a.balance or ("yes" if a.kind == "paper" else "no")) == "yes" else (lambda rs, seed: list(rs))
    scenes = sorted({r["scene"] for r in rows})
    try:
        check_split(scenes, "train", "the evaluator's training data")
    except ValueError as e:
        raise SystemExit(f"flynerf evaluator train: {e}") from None
    if a.test_renders is not None:
        if a.test_scenes or a.test_data is not None or a.test_nerfs is not None:
            raise SystemExit("flynerf evaluator train: --test-renders splits DATA's renders, not with --test-scenes, "
                             "--test-nerfs or --test-data")
        k = round(a.test_renders * len(rows)) if 0 < a.test_renders < 1 else 0
        if not 1 <= k < len(rows):
            raise SystemExit(f"flynerf evaluator train: --test-renders takes a fraction in (0, 1) of DATA's {len(rows)} "
                             f"renders that holds out at least one and keeps one, got {a.test_renders}")
        pick = set(np.random.default_rng(a.seed).choice(len(rows), size=k, replace=False).tolist())
        test = set()
        train_rows = take([r for i, r in enumerate(rows) if i not in pick], a.seed)
        test_rows = test_rows_of([r for i, r in enumerate(rows) if i in pick])
    elif a.test_nerfs is not None:
        if a.test_scenes or a.test_data is not None:
            raise SystemExit("flynerf evaluator train: --test-nerfs splits DATA's NeRFs, not with --test-scenes or "
                             "--test-data")
        nerfs = sorted({r["nerf"] for r in rows})
        k = round(a.test_nerfs * len(nerfs)) if 0 < a.test_nerfs < 1 else 0
        if not 1 <= k < len(nerfs):
            raise SystemExit(f"flynerf evaluator train: --test-nerfs takes a fraction in (0, 1) that holds out at least "
                             f"one of DATA's {len(nerfs)} NeRFs and keeps one, got {a.test_nerfs}")
        held = set(np.random.default_rng(a.seed).choice(nerfs, size=k, replace=False).tolist())
        test = set()  # no scene is unseen
        train_rows = take([r for r in rows if r["nerf"] not in held], a.seed)
        test_rows = test_rows_of([r for r in rows if r["nerf"] in held])
    elif a.test_data is not None:
        if a.test_scenes:
            raise SystemExit("flynerf evaluator train: --test-scenes or --test-data, not both")
        test_rows = test_rows_of(load_rows(a.test_data))
        if not test_rows:
            raise SystemExit(f"flynerf evaluator train: no rows in {a.test_data}/rows")
        test = {r["scene"] for r in test_rows}
        if test & set(scenes):
            raise SystemExit(f"flynerf evaluator train: {sorted(test & set(scenes))} in both DATA and --test-data")
        train_rows = take(rows, a.seed)
    else:
        test = set(a.test_scenes or scenes[-1:])
        if not test < set(scenes):
            raise SystemExit(f"--test-scenes must be some, not all, of {scenes}")
        train_rows = take([r for r in rows if r["scene"] not in test], a.seed)
        test_rows = test_rows_of([r for r in rows if r["scene"] in test])
    test_root = a.test_data if a.test_data is not None else a.data
    calib_rows, folds = [], []
    if a.calibrate_folds is not None:  # every scene fitted on; the calibration from networks that left it out
        left = sorted({r["scene"] for r in train_rows})
        if a.kind != "evidence" or a.calibrate_scenes:
            raise SystemExit("flynerf evaluator train: --calibrate-folds is for --kind evidence, not with "
                             "--calibrate-scenes")
        if not 2 <= a.calibrate_folds <= len(left):
            raise SystemExit(f"flynerf evaluator train: --calibrate-folds takes 2 to {len(left)} (DATA's training "
                             f"scenes), got {a.calibrate_folds}")
        folds = [left[i :: a.calibrate_folds] for i in range(a.calibrate_folds)]
    elif a.calibration is not None:
        raise SystemExit("flynerf evaluator train: --calibration chooses how --calibrate-folds' folds are used; "
                         "give --calibrate-folds")
    elif a.kind == "evidence":  # its calibration is fitted on scenes it was not fitted on
        left = sorted({r["scene"] for r in train_rows})
        calib = set(a.calibrate_scenes or left[-2:])
        if not calib < set(left):
            raise SystemExit(f"flynerf evaluator train: --calibrate-scenes must be some, not all, of {left}")
        calib_rows = [r for r in rows if r["scene"] in calib and not r.get("truth")]
        train_rows = [r for r in train_rows if r["scene"] not in calib]
    elif a.calibrate_scenes:
        raise SystemExit("flynerf evaluator train: --calibrate-scenes is for --kind evidence (the paper's CNN is not "
                         "calibrated)")
    if not train_rows:
        raise SystemExit("no balanced training data (one class is missing)")
    if a.kind == "evidence":
        how = (a.calibration or FOLD_CALIBRATION) if folds else "pooled"
        cfg = EvidenceConfig(members=a.ensemble, curves=len(folds) if how == "mixture" else 1)
        prep = Preprocess(size=cfg.input_hw, mean=(0.5,) * 3 + (0.5,) * 4, std=(0.25,) * 3 + (0.5,) * 4,
                          inputs=("rgb", "err", "spread", "seen", "acc"))
        one = dataclasses.replace(cfg, members=1, curves=1)
        make = lambda: EvidenceCNN(one)  # noqa: E731
    else:
        cfg = EvaluatorConfig()
        prep = Preprocess(size=cfg.input_hw)
        make = lambda: EvaluatorCNN(cfg)  # noqa: E731
    targets = ([r["label"] for r in train_rows] if a.soft_labels is None else
               soft_label([r["psnr"] for r in train_rows], [r["ssim"] for r in train_rows], *a.soft_labels))
    x_train = _load_inputs(a.data, train_rows, prep)

    def fit(x, y, seed, net):
        return train_evaluator(x, y, None, prep, epochs=a.epochs, seed=seed, log=lambda m: print(m, file=sys.stderr),
                               colour_jitter=a.colour_jitter, shift_px=a.shift, weight_decay=a.weight_decay, model=net)

    def fit_members(x, y, seed):  # member j from seed + 1000 j: one network is the seed's own, as before ensembles
        fitted = [fit(x, y, seed + 1000 * j, make()) for j in range(a.ensemble)]
        return [n for n, _ in fitted], [float(np.mean(e)) for e in zip(*(ls for _, ls in fitted))]

    nets, losses = fit_members(x_train, targets, a.seed)
    model = nets[0] if len(nets) == 1 else EvidenceEnsemble.of(nets)
    if a.kind == "evidence" and cfg.curves > 1:  # room for one calibration curve a fold, as build() makes from cfg
        model.calibration = torch.tensor([1.0, 0.0] * cfg.curves)
    calibration, cal_logits, cal_labels, cal_fold = None, None, None, None  # raw logits where it was not fitted
    if folds:
        per, cal_labels, cal_fold = [], [], []
        y_train, truth = np.asarray(targets, np.float32), np.array([bool(r.get("truth")) for r in train_rows])
        for k, fold in enumerate(folds):
            print(f"calibration fold {k + 1}/{len(folds)}: fitted without {', '.join(fold)}", file=sys.stderr)
            out = np.array([r["scene"] in fold for r in train_rows])
            nets_k, _ = fit_members(x_train[~out], y_train[~out], a.seed + 1 + k)
            x_k = prep(x_train[out & ~truth])
            per.append(np.stack([raw_logits(n, x_k) for n in nets_k]))
            cal_labels += [r["label"] for r, s in zip(train_rows, out & ~truth) if s]
            cal_fold += [k] * int((out & ~truth).sum())
        cal_logits = np.concatenate(per, 1)
        calibration = {"scenes": sorted(s for f in folds for s in f), "folds": folds, "how": how,
                       "cross_fold_ece": {h: e if e is None else round(e, 4) for h in ("pooled", "mixture")
                                          for e in [cross_fold_ece(cal_logits.mean(0), cal_labels, cal_fold, h)]}}
    elif calib_rows:
        x_c = prep(_load_inputs(a.data, calib_rows, prep))
        cal_logits, cal_labels = np.stack([raw_logits(n, x_c) for n in nets]), [r["label"] for r in calib_rows]
        calibration = {"scenes": sorted({r["scene"] for r in calib_rows})}
    groups = cal_fold if calibration is not None and calibration.get("how") == "mixture" else None
    if calibration is not None:  # the ensemble is calibrated as it scores: on its members' mean logit
        try:
            curves = set_calibration(model, cal_logits.mean(0), cal_labels, groups)
        except ValueError as e:
            raise SystemExit(f"flynerf evaluator train: {e}; give --calibration pooled or fewer folds") from None
        calibration.update(n=len(cal_labels), scale_bias=[round(c, 5) for ab in curves for c in ab])
    y_test, psnr_test = np.array([r["label"] for r in test_rows]), np.array([r["psnr"] for r in test_rows])
    x_test = prep(_load_inputs(test_root, test_rows, prep))
    with torch.no_grad():
        x = torch.from_numpy(x_test)
        score = torch.cat([model(x[i : i + 64]) for i in range(0, len(x), 64)]).numpy()
    report = metrics(score, y_test, psnr_test)
    if len(nets) > 1:  # what each member would have been as the one network, calibrated on its own logits
        report["members"] = []
        for j, net in enumerate(nets):
            curves = [(1.0, 0.0)] if cal_logits is None else platt_curves(cal_logits[j], cal_labels, groups)
            m = metrics(platt_curves_prob(curves, raw_logits(net, x_test)), y_test, psnr_test)
            report["members"].append({k: m[k] for k in ("accuracy", "roc_auc", "spearman_psnr", "ece")})
    report.update(test_scenes=sorted(test), n_train=len(train_rows), params=count_params(model), losses=losses,
                  ensemble=a.ensemble,
                  balanced=take is balanced, soft_labels=a.soft_labels,
                  augment={"flip": True, "colour_jitter": a.colour_jitter, "shift": a.shift,
                           "weight_decay": a.weight_decay},
                  test_data=None if a.test_data is None else str(a.test_data),
                  split="render" if a.test_renders is not None else "nerf" if a.test_nerfs is not None else "scene",
                  **({"test_nerfs": sorted(held)} if a.test_nerfs is not None else {}),
                  **({"calibration": calibration} if calibration else {}))
    a.out.mkdir(parents=True, exist_ok=True)
    torch.save(model.state_dict(), a.out / "model.pt")
    (a.out / "config.json").write_text(json.dumps({"kind": a.kind, "model": dataclasses.asdict(cfg),
                                                   "preprocess": json.loads(prep.to_json()), "report": report}, indent=1))
    print(json.dumps({k: v for k, v in report.items() if k != "losses"}))
    return 0


def cmd_export(argv) -> int:
    import torch

    from .model import build
    from .onnx_io import export_onnx
    from .preprocess import Preprocess

    p = argparse.ArgumentParser(prog="flynerf evaluator export", description="export a trained evaluator to ONNX")
    p.add_argument("model", type=Path)
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args(argv)
    body = json.loads((a.model / "config.json").read_text())
    model = build(body.get("kind", "paper"), body["model"])
    model.load_state_dict(torch.load(a.model / "model.pt", weights_only=True))
    print(export_onnx(model, Preprocess.from_json(json.dumps(body["preprocess"])), a.out))
    return 0


def cmd_score(argv) -> int:
    from PIL import Image

    from flynerf.shared.cliargs import image_size

    from .onnx_io import Scorer, default_model_path

    p = argparse.ArgumentParser(prog="flynerf evaluator score",
                                description="score images, or what a trained run renders at given poses, with an "
                                            "ONNX evaluator")
    p.add_argument("images", nargs="*", type=Path, help="renders to score (not with --run)")
    p.add_argument("--run", type=Path, default=None,
                   help="a trained run: render it at --poses and score the renders, the run's own training images "
                        "as the references")
    p.add_argument("--poses", type=Path, default=None,
                   help="with --run: a transforms.json (poses and intrinsics) or a JSON list of "
                        "{position_m, yaw_deg, pitch_deg}, as 'flynerf render' takes")
    p.add_argument("--data", type=Path, default=None,
                   help="with --run: the run's dataset folder, where it is no longer where the run was trained from")
    p.add_argument("--size", type=image_size, default=None,
                   help="with --run: the image size of a pose list (default 320x180; its aspect is what counts, "
                        "renders are made at the evaluator's input width)")
    p.add_argument("--fov-deg", type=float, default=69.4, help="with --run: horizontal field of view of a pose list")
    p.add_argument("--model", type=Path, default=None, help="ONNX model (default: the shipped one)")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    try:
        scorer = Scorer(a.model or default_model_path())
    except (OSError, ValueError) as e:
        raise SystemExit(f"flynerf evaluator score: {e}") from None
    if a.run is not None:
        return _score_run(a, scorer)
    if a.poses is not None or a.data is not None:
        raise SystemExit("flynerf evaluator score: --poses and --data go with --run")
    if not a.images:
        raise SystemExit("flynerf evaluator score: give images to score, or --run RUN --poses POSES")
    if scorer.needs_evidence:
        raise SystemExit(f"flynerf evaluator score: {a.model or default_model_path()} takes evidence maps beside the "
                         f"render: score a run's renders with --run RUN --poses POSES")
    imgs = []
    for path in a.images:
        try:
            imgs.append(np.asarray(Image.open(path).convert("RGB")))
        except OSError as e:
            raise SystemExit(f"flynerf evaluator score: cannot read {path}: {e}") from None
    if len({im.shape for im in imgs}) != 1:
        raise SystemExit("flynerf evaluator score: images must share one size")
    probs = scorer.score(np.stack(imgs))
    out = [{"image": str(p_), "probability": round(float(s), 5)} for p_, s in zip(a.images, probs)]
    print(json.dumps(out) if a.json else "\n".join(f"{o['probability']:.3f}  {o['image']}" for o in out))
    return 0


def _score_run(a, scorer) -> int:
    from flynerf.ground.nerf.cli import cameras_of
    from flynerf.ground.nerf.runfolder import load_run

    from .runscore import run_references, score_views

    if a.images:
        raise SystemExit("flynerf evaluator score: images or --run, not both")
    if a.poses is None:
        raise SystemExit("flynerf evaluator score: --run needs --poses (a transforms.json or a pose list)")
    try:
        model, body = load_run(a.run)
        cams = cameras_of(a.poses, a.size, a.fov_deg)
        refs = run_references(model, body, a.data)
    except (OSError, ValueError) as e:
        raise SystemExit(f"flynerf evaluator score: {e}") from None
    say = lambda i, n: print(f"\rscored {i}/{n}", end="", file=sys.stderr, flush=True)  # noqa: E731
    probs, signals = score_views(model, scorer, cams, refs, progress=say)
    print(file=sys.stderr)
    if a.json:
        print(json.dumps({"run": str(a.run), "poses": str(a.poses), "model": str(a.model or "shipped"),
                          "kind": "evidence" if scorer.needs_evidence else "paper",
                          "probability": [round(float(x), 5) for x in probs],
                          "signals": [{k: round(v, 5) for k, v in sg.items()} for sg in signals]}))
    else:
        for i, (x, sg) in enumerate(zip(probs, signals)):
            print(f"{i:5d}  {x:.3f}  coverage {sg['coverage']:.2f}  err {sg['err']:.3f}  nearest {sg['nearest_m']:.2f} m")
    return 0


def cmd_ship(argv) -> int:
    """Export a trained model into the package with its model card (what a fresh install scores with)."""
    from collections import Counter

    from .dataset import default_recipe, load_rows, row_recipe

    p = argparse.ArgumentParser(prog="flynerf evaluator ship", description=cmd_ship.__doc__)
    p.add_argument("model", type=Path, help="folder written by 'flynerf evaluator train'")
    p.add_argument("--data", type=Path, required=True, help="the dataset it was trained from")
    p.add_argument("--commands", default="", help="the commands that made it, for the card")
    p.add_argument("--dest", type=Path, default=Path(__file__).parent / "models",
                   help="where evaluator.onnx, model.json and MODEL_CARD.md go (default: the package's, what "
                        "a fresh install scores with; elsewhere, for 'flynerf demo --evaluator')")
    a = p.parse_args(argv)
    body = json.loads((a.model / "config.json").read_text())
    rep = body["report"]
    if rep.get("split", "scene") != "scene":
        what = {"nerf": "NeRFs", "render": "renders"}[rep["split"]]
        raise SystemExit(f"flynerf evaluator ship: {a.model} was judged on held-out {what} of its training "
                         f"scenes (--test-{what.lower()}), not on unseen scenes; ship a model trained with a scene split")
    dest = a.dest
    dest.mkdir(exist_ok=True)
    onnx_path = dest / "evaluator.onnx"
    cmd_export([str(a.model), "--out", str(onnx_path)])
    rows = load_rows(a.data)
    if rep.get("test_data"):  # held out in a dataset of its own (the simulator's test scenes)
        rows += [r for r in load_rows(rep["test_data"]) if not r.get("truth")]
    per_scene = Counter(r["scene"] for r in rows)
    lows = Counter(r["scene"] for r in rows if r["label"] == 0)
    nerfs = len({r["nerf"] for r in rows})
    recipes = {json.dumps(row_recipe(r), sort_keys=True) for r in rows}
    skies = {r["settings"].get("open_sky_margin_deg") for r in rows}
    grounds = {r["settings"].get("far_ground_m") for r in rows}
    shares = {r["settings"].get("inner_share") or 0.5 for r in rows}  # rows without one: the engine's default
    profiles = {r["settings"].get("sky_profile") or 0 for r in rows}  # rows without one: none, the engine's default
    kind = body.get("kind", "paper")
    cal = rep.get("calibration", {})
    members = body["model"].get("members", 1)
    card = {"kind": kind, "nerf": json.loads(recipes.pop()) if len(recipes) == 1 else None,
            "open_sky_margin_deg": skies.pop() if len(skies) == 1 else None,
            "far_ground_m": grounds.pop() if len(grounds) == 1 else None,
            "inner_share": shares.pop() if len(shares) == 1 else None,
            "sky_profile": profiles.pop() if len(profiles) == 1 else None,
            "test_scenes": rep["test_scenes"], "train_scenes": sorted(set(per_scene) - set(rep["test_scenes"])),
            "renders": len(rows), "nerfs": nerfs, "low_fraction": round(sum(lows.values()) / max(1, len(rows)), 3),
            "n_train_balanced": rep["n_train"], "params": rep["params"], "model": body["model"],
            "preprocess": body["preprocess"], "held_out": {k: rep[k] for k in ("accuracy", "roc_auc", "ece", "confusion",
                                                                              "spearman_psnr", "n", "reliability")
                                                           if k in rep},
            **({"calibration": rep["calibration"]} if "calibration" in rep else {})}
    (dest / "model.json").write_text(json.dumps(card, indent=1))
    about = (["The paper's CNN (three 3x3 convolutions 32/64/128 with ReLU and 2x2 max-pooling, two fully connected",
              "layers with ReLU and dropout 0.5, a sigmoid output), binary cross-entropy, 20 epochs (augmentation below)."]
             if kind == "paper" else
             ["The evidence model: a small CNN (three 3x3 convolutions 16/32/64 with ReLU and 2x2 max-pooling, mean- and",
              "max-pooled, beside each input's mean; one hidden layer of 32) on the render *and* its evidence maps —",
              "the NeRF's training images reprojected into it through its depth (`flynerf.ground.evaluator.evidence`:",
              "error against them, their disagreement, how many saw each pixel, the opacity) — binary cross-entropy"
              + ("" if not (soft := rep.get("soft_labels")) else
                 f"\non soft targets (the chance of a high label were the PSNR and SSIM known to {soft[0]:g} dB and "
                 f"{soft[1]:g}: `labels.soft_label`)") + ",",
              *(["then Platt-calibrated out of fold: on the scores that "
                 f"{len(cal['folds'])} more {'ensembles' if members > 1 else 'networks'}, each fitted without some "
                 "of the training scenes,", f"gave those scenes (scale, bias {cal['scale_bias']})."
                 if cal.get("how", "pooled") == "pooled" else
                 f"gave those scenes: one curve a fold, their probabilities averaged (scale, bias pairs "
                 f"{cal['scale_bias']}; out of fold, ECE {cal['cross_fold_ece']['mixture']} against one pooled "
                 f"curve's {cal['cross_fold_ece']['pooled']})."] if "folds" in cal else
                ["then Platt-calibrated on training scenes it was not fitted on"
                 + (f" ({', '.join(cal['scenes'])}: scale, bias {cal['scale_bias']})." if cal else ".")]),
              *([f"It is an ensemble of {members} such networks, each fitted from its own seed: the mean of their "
                 "logits, calibrated as one."] if members > 1 else [])])
    lines = ["# FlyNeRF evaluator — model card", "", *about,
             "It scores a NeRF render: the probability that it is *high* quality (not SSIM < 0.7 and PSNR < 20 dB).", "",
             "## Data", "",
             f"{len(rows)} renders of {nerfs} NeRFs, 128x96, each compared with",
             "ground truth: NeRFs of deliberately varied quality (views, training length, pose noise, dark and noisy",
             "inputs) rendered on a sphere band around the scene, and NeRFs of the mission's own survey rendered where",
             "the mission's held-out poses are drawn (good where the survey saw, bad where it did not).",
             *([f"Every NeRF was trained with the open sky (the sky above the scene's bounds and up to "
                f"{card['open_sky_margin_deg']:g} degrees under the horizon drawn by the environment map)"
                + (f" and the far ground (the ground beyond {card['far_ground_m']:g} m drawn by the far-ground texture)"
                   if card["far_ground_m"] is not None else "")
                + ", as the mission trains by default: the model has seen clean-sky renders, not fog."]
               if card["open_sky_margin_deg"] is not None else []),
             (f"Every NeRF's box of interest took {card['inner_share']:g} of its grid's vertices along each axis."
              if card["inner_share"] is not None else "The NeRFs' boxes of interest took different shares of their grids."),
             (f"Every NeRF's sky had a profile of {card['sky_profile']} cells by elevation." if card["sky_profile"]
              else "No NeRF's sky had a profile by elevation." if card["sky_profile"] == 0
              else "Some NeRFs' skies had a profile by elevation, some not."),
             *(["", "Every NeRF's recipe (`TrainConfig`, the seed aside; `model.json`'s `nerf`), where it differs from "
                "the engine's default:", "",
                *[f"- `{k}`: {json.dumps(v)}" for k, v in card["nerf"].items() if v != default_recipe().get(k)]]
               if card["nerf"] is not None else ["", "The NeRFs' recipes differ (`model.json`'s `nerf` is null)."]),
             *([f"The held-out scenes' renders are a dataset of their own (`{Path(rep['test_data']).name}/`, made by",
                "`flynerf evaluator dataset --heldout`): the simulator's test scenes, the ones the mission is",
                "demonstrated on; every training scene was trained on"
                + (", but those the calibration was fitted on."
                   if "calibration" in rep and "folds" not in rep["calibration"] else ".")]
               if rep.get("test_data") else []), "",
             "| scene | renders | low quality | role |", "|---|---|---|---|"]
    for sc in sorted(per_scene):
        role = ("held out (never trained on)" if sc in rep["test_scenes"]
                else "training, calibration out of fold" if sc in cal.get("scenes", []) and "folds" in cal
                else "calibration (not fitted on)" if sc in cal.get("scenes", []) else "training")
        lines.append(f"| {sc} | {per_scene[sc]} | {lows[sc]} | {role} |")
    lines += ["", (f"Training used a 50/50 class balance of the training scenes: {rep['n_train']} renders"
                   if rep.get("balanced", True) else f"Training used every render of the training scenes: {rep['n_train']}")
              + ("." if "calibration" not in rep or "folds" in rep["calibration"] else
                 f" ({rep['calibration']['n']} more, of {', '.join(rep['calibration']['scenes'])}, fitted the calibration)."),
              "",
              "## Settings", "", f"- network: {json.dumps(body['model'])}, {rep['params']:,} parameters",
              f"- preprocessing (carried in the ONNX metadata): {json.dumps(body['preprocess'])}",
              f"- training augmentation: {json.dumps(rep.get('augment', {'flip': True}))}",
              f"- file: `evaluator.onnx`, {onnx_path.stat().st_size / 1e6:.1f} MB, float32", "",
              "## Held-out metrics (scenes never seen in training)", "",
              f"- accuracy {rep['accuracy']}, ROC AUC {rep['roc_auc']}, Spearman(score, PSNR) {rep['spearman_psnr']},"
              f" ECE {rep.get('ece', '—')}, n = {rep['n']}", f"- confusion (threshold 0.5): {json.dumps(rep['confusion'])}",
              "- reliability (score bin -> fraction actually high):"]
    lines += [f"  - {r['bin']}: n = {r['n']}, mean score {r['mean_score']}, high {r['frac_high']}" for r in rep["reliability"]]
    lines += ["", "## How it was made", "", "```", a.commands or "(see the closing note)", "```", ""]
    (dest / "MODEL_CARD.md").write_text("\n".join(lines))
    print(onnx_path)
    return 0


COMMANDS = {"dataset": cmd_dataset, "train": cmd_train, "export": cmd_export, "score": cmd_score, "ship": cmd_ship}


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in COMMANDS:
        print("usage: flynerf evaluator {dataset,train,export,score,ship} ...", file=sys.stderr)
        return 2
    return COMMANDS[argv[0]](argv[1:])
