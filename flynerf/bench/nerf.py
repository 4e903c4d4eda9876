"""``flynerf bench nerf``: train for a time budget, then evaluate on the held-out views.

Prints one JSON line: held-out PSNR and SSIM (means), steps, training seconds and seconds a
step, samples a training ray, rendering speed, image size, the number of training and held-out
views, the device, and the process's peak resident memory (``peak_rss_mb``: loading, training
and rendering together).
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
    # the data options minus the positional
    tmp = argparse.ArgumentParser(add_help=False)
    add_data_args(tmp)
    for act in tmp._actions:
        if act.option_strings and act.dest != "help":
            p._add_action(act)
    a = p.parse_args(argv)
    if a.seconds is None and a.steps is None:
        a.seconds = 180.0
    _setup(a.device)
    from flynerf.ground.nerf.evaluate import evaluate, summary
    from flynerf.ground.nerf.trainer import Trainer

    t0 = time.perf_counter()
    ds = load_data(a)
    load_s = time.perf_counter() - t0
    tr = Trainer(ds, train_config(a), log=(lambda m: None) if a.json else None)
    info = tr.fit(seconds=a.seconds, steps=a.steps, progress=not a.json)
    views, vps = evaluate(tr.model, ds)
    h, w = ds.hw
    out = {**summary(views), "steps": info["steps"], "train_s": info["train_s"], "render_views_per_s": round(vps, 2),
           "width": w, "height": h, "n_train": len(ds.train_idx), "n_test": len(ds.test_idx), "device": a.device,
           "data": a.data, "format": ds.fmt, "grid_res": info["res"], "load_s": round(load_s, 1),
           "rays_per_step": tr.cfg.rays_per_step, "mixed_precision": tr.amp, "backend": tr.model.field.backend,
           "s_per_step": info["s_per_step"], "samples_per_ray": info["samples_per_ray"],
           "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)}
    if tr.device.type == "cuda":
        import torch

        out["gpu"] = torch.cuda.get_device_name(tr.device)
        out["gpu_peak_mb"] = round(torch.cuda.max_memory_allocated(tr.device) / 2**20)
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
