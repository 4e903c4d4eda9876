"""``flynerf bench nerf``: train for a time budget, then evaluate on the held-out views.

Prints one JSON line: held-out PSNR and SSIM (means), steps, training seconds and seconds a
step, samples a training ray, rendering speed, image size, the number of training and held-out
views, the device, and the process's peak resident memory (``peak_rss_mb``: loading, training
and rendering together; the rendering speed leaves out a first view, rendered untimed, in which
numba may compile its kernel). ``--train-views N`` adds the PSNR and SSIM of every Nth training view
(``train_psnr``, ``train_ssim``; rendered as novel views, without their per-image colour terms):
how well the model fits what it saw, against how well it does on what it did not.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time

# Each command imports what it runs inside itself (torch, onnxruntime, Zenoh, MAVSDK, the simulator):
# ``--help`` and every other command load none of it.

__all__ = ["main"]


def main(argv: list[str]) -> int:
    from flynerf.ground.nerf.cli import _setup, add_data_args, add_train_args, load_data, train_config

    p = argparse.ArgumentParser(prog="flynerf bench nerf", description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True, help="dataset folder or sim scene name")
    add_train_args(p)
    p.add_argument("--json", action="store_true")
    p.add_argument("--train-views", type=int, default=0, metavar="N",
                   help="also score every Nth training view (train_psnr, train_ssim); 0: none")
    # the data options minus the positional
    tmp = argparse.ArgumentParser(add_help=False)
    add_data_args(tmp)
    for act in tmp._actions:
        if act.option_strings and act.dest != "help":
            p._add_action(act)
    a = p.parse_args(argv)
    if a.train_views < 0:
        p.error(f"--train-views must be 0 (none) or a step between training views, got {a.train_views}")
    if a.seconds is None and a.steps is None:
        a.seconds = 180.0
    _setup(a.device)
    from flynerf.ground.nerf.data import DatasetError
    from flynerf.ground.nerf.evaluate import evaluate, summary
    from flynerf.ground.nerf.render import render_view
    from flynerf.ground.nerf.trainer import Trainer

    t0 = time.perf_counter()
    ds = load_data(a)
    load_s = time.perf_counter() - t0
    try:
        tr = Trainer(ds, train_config(a), log=(lambda m: None) if a.json else None)
    except DatasetError as e:
        raise SystemExit(f"flynerf: {e}") from None
    info = tr.fit(seconds=a.seconds, steps=a.steps, progress=not a.json)
    # one view first, untimed: where numba has no cached render kernel (a fresh install, an edited
    # kernel) it compiles in the first render, which the speed would otherwise count
    render_view(tr.model, ds.cam2world[ds.test_idx[0]], ds.intrinsics[ds.test_idx[0]])
    views, vps = evaluate(tr.model, ds)
    h, w = ds.hw
    out = {**summary(views), "steps": info["steps"], "train_s": info["train_s"], "render_views_per_s": round(vps, 2),
           "width": w, "height": h, "n_train": len(ds.train_idx), "n_test": len(ds.test_idx), "device": a.device,
           "data": a.data, "format": ds.fmt, "grid_res": info["res"], "load_s": round(load_s, 1),
           "rays_per_step": tr.cfg.rays_per_step, "mixed_precision": tr.amp, "backend": tr.model.field.backend,
           "s_per_step": info["s_per_step"], "samples_per_ray": info["samples_per_ray"],
           "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)}
    if a.train_views:
        fit = summary(evaluate(tr.model, ds, ds.train_idx[:: a.train_views])[0])
        out.update(train_psnr=fit["psnr"], train_ssim=fit["ssim"])
    if tr.device.type == "cuda":
        import torch

        out["gpu"] = torch.cuda.get_device_name(tr.device)
        out["gpu_peak_mb"] = round(torch.cuda.max_memory_allocated(tr.device) / 2**20)
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
