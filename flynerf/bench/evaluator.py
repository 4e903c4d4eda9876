"""``flynerf bench evaluator``: the shipped ONNX evaluator on scenes it never saw in training.

The held-out scenes are the ones its model card names. Their renders come from ``--data``
(a folder made by ``flynerf evaluator dataset``, with ``--heldout`` for the simulator's test
scenes); when it holds none for those scenes, a small held-out set is generated first into the
cache (``--nerfs-per-scene`` NeRFs of varied quality per scene, once: about two minutes a NeRF on
a 2-core CPU), its NeRFs trained with the open sky (and the far ground) when the card says the model's were, and
with the box of interest's share of the grid the card names.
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

#: (PSNR dB, SSIM) errors at which ``label_ceiling`` is reported
CEILING_SIGMAS = ((0.5, 0.02), (1.0, 0.03), (2.0, 0.07))


def main(argv: list[str]) -> int:
    from flynerf.ground.evaluator import Scorer, default_model_path
    from flynerf.ground.evaluator.cli import _load_images, metrics
    from flynerf.ground.evaluator.dataset import generate, load_rows, plan_heldout_variants, plan_variants
    from flynerf.ground.evaluator.labels import label_ceiling

    p = argparse.ArgumentParser(prog="flynerf bench evaluator", description=__doc__.split("\n\n")[0])
    p.add_argument("--model", type=Path, default=None, help="ONNX model (default: the shipped one)")
    p.add_argument("--data", type=Path, default=None,
                   help="held-out renders (default: a cache folder, generated once; one per kind of sky)")
    p.add_argument("--nerfs-per-scene", type=int, default=4)
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    path = a.model or default_model_path()
    card = json.loads((path.parent / "model.json").read_text()) if (path.parent / "model.json").is_file() else {}
    test_scenes = card.get("test_scenes")
    if not test_scenes:
        raise SystemExit(f"flynerf bench evaluator: {path.parent}/model.json names no held-out scenes")
    sky, ground = card.get("open_sky_margin_deg"), card.get("far_ground_m")
    share = card.get("inner_share")  # None (not recorded, or mixed): the engine's default
    share = None if share == 0.5 else share
    if a.data is None:
        a.data = Path.home() / ".cache" / "flynerf" / ("evaluator-heldout" + (f"-o{sky:g}" if sky is not None else "")
                                                      + (f"-f{ground:g}" if sky is not None and ground is not None else "")
                                                      + (f"-i{share:g}" if share is not None else ""))
    rows = [r for r in (load_rows(a.data) if a.data.is_dir() else []) if r["scene"] in test_scenes and not r.get("truth")]
    if not rows:
        print(f"no held-out renders in {a.data}: generating them (once)", file=sys.stderr)
        from flynerf.sim.world import SPLITS

        if set(test_scenes) <= set(SPLITS["test"]):  # the same set 'flynerf evaluator dataset --heldout N' makes
            variants = plan_heldout_variants([s for s in SPLITS["test"] if s in test_scenes], a.nerfs_per_scene)
        else:
            variants = plan_variants(test_scenes, a.nerfs_per_scene * len(test_scenes), seed=4242)
        if sky is not None:
            variants = [dataclasses.replace(v, open_sky_margin_deg=sky, far_ground_m=ground) for v in variants]
        if share is not None:
            variants = [dataclasses.replace(v, inner_share=share) for v in variants]
        generate(a.data, variants, progress=lambda m: print(m, file=sys.stderr, flush=True))
        rows = [r for r in load_rows(a.data) if r["scene"] in test_scenes and not r.get("truth")]
    scorer = Scorer(path)
    images = _load_images(a.data, rows)
    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        score = scorer.score(images)
        best = min(best, time.perf_counter() - t)
    y = np.array([r["label"] for r in rows])
    m = metrics(score, y, np.array([r["psnr"] for r in rows]))
    import onnx

    params = sum(int(np.prod(t.dims)) for t in onnx.load(str(path)).graph.initializer)
    out = {"accuracy": m["accuracy"], "roc_auc": m["roc_auc"], "n_test": len(rows), "n_test_scenes": len(test_scenes),
           "test_scenes": test_scenes, "spearman_psnr": m["spearman_psnr"], "scored_per_s": round(len(rows) / best, 1),
           "params": params, "model_mb": round(path.stat().st_size / 1e6, 2), "confusion": m["confusion"],
           "low_fraction": round(float((y == 0).mean()), 3)}
    # what these labels allow a scorer without the reference: one that knew PSNR and SSIM this well
    out["label_ceiling"] = [label_ceiling([r["psnr"] for r in rows], [r["ssim"] for r in rows], sd, ss)
                            for sd, ss in CEILING_SIGMAS]
    wrong = np.argsort(-np.abs(score - y))[:5]
    out["worst_errors"] = [{"path": rows[i]["path"], "label": int(y[i]), "score": round(float(score[i]), 3),
                            "psnr": rows[i]["psnr"], "ssim": rows[i]["ssim"]} for i in wrong if (score[i] >= 0.5) != y[i]]
    print(json.dumps(out), flush=True)
    return 0
