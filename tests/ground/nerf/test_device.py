"""The engine's device handling, checked without a GPU.

No CUDA here, so two stand-ins: (1) with torch's *default* device set to ``meta``, every tensor
the torch path creates without naming a device lands on ``meta`` and breaks the first operation
that mixes it with the model's CPU tensors — exactly the tensors that would stay on the CPU
beside a CUDA model; (2) bfloat16 autocast runs on the CPU too, so the mixed-precision step is
exercised here as it would run on a GPU.
"""

import dataclasses

import numpy as np
import pytest
import torch

from flynerf.ground.nerf.data import load_dataset
from flynerf.ground.nerf.evaluate import evaluate
from flynerf.ground.nerf.export import mesh
from flynerf.ground.nerf.field import FieldConfig
from flynerf.ground.nerf.model import ModelConfig
from flynerf.ground.nerf.render import render_view
from flynerf.ground.nerf.config import TrainConfig
from flynerf.ground.nerf.device import rays_per_step_for, resolve_device
from flynerf.ground.nerf.runfolder import load_run, resume, save_run, warm_start
from flynerf.ground.nerf.trainer import Trainer

TORCH_CFG = TrainConfig(rays_per_step=1024, model=ModelConfig(field=FieldConfig(res_schedule=(16, 24), upsample_at=(0.5,),
                                                                                backend="torch")))


class _DefaultDevice:
    def __init__(self, name):
        self.name = name

    def __enter__(self):
        torch.set_default_device(self.name)

    def __exit__(self, *exc):
        torch.set_default_device(None)


@pytest.mark.parametrize("kind", ["object", "scene"])
def test_torch_path_keeps_every_tensor_on_the_model_device(tiny_blender, tmp_path, kind):
    """Train (carving, upsampling, occupancy, distortion / TV, pose refinement), evaluate, save,
    load, resume, warm-start and mesh on the torch backend with the default device elsewhere."""
    ds = load_dataset(tiny_blender)
    cfg = dataclasses.replace(TORCH_CFG, preset=kind, model=dataclasses.replace(TORCH_CFG.model, pose_refine=True))
    with _DefaultDevice("meta"):
        tr = Trainer(ds, cfg, log=lambda m: None)
        tr.fit(steps=30, progress=False)
        views, _ = evaluate(tr.model, ds, ds.test_idx[:1])
        save_run(tmp_path / "run", tr)
        model, _ = load_run(tmp_path / "run")
        again = render_view(model, ds.cam2world[ds.test_idx[0]], ds.intrinsics[ds.test_idx[0]])
        tr2 = resume(tmp_path / "run", ds, log=lambda m: None)
        tr2.fit(steps=35, progress=False)
        tr3 = warm_start(tmp_path / "run", ds, log=lambda m: None)
        tr3.fit(steps=3, progress=False)
        if kind == "object":
            v, f, c = mesh(tr.model)
    assert np.isfinite(views[0].psnr) and np.isfinite(again.rgb).all()
    assert tr.model.device.type == "cpu" and all(p.device.type == "cpu" for p in tr.model.parameters())
    if kind == "object":
        assert len(v) and len(f)


def test_mixed_precision_step_trains(tiny_scene):
    """bfloat16 autocast (what ``mixed_precision`` turns on, by default on CUDA) changes the
    arithmetic (the losses differ from float32's) and still learns as well; the tables stay
    float32. A drone scene: per-image appearance and pose refinement on."""
    ds = load_dataset(tiny_scene)
    torch.set_num_threads(2)
    model = dataclasses.replace(TORCH_CFG.model, pose_refine=True)
    losses = {}
    for amp in (False, True):
        cfg = dataclasses.replace(TORCH_CFG, model=model, mixed_precision=amp, rays_per_step=512)
        tr = Trainer(ds, cfg, log=lambda m: None)
        assert tr.amp is amp and tr.model.cfg.appearance
        first = [tr.train_step(0.0)[0] for _ in range(5)]
        for _ in range(25):
            tr.train_step(0.5)
        last = np.mean([tr.train_step(1.0)[0] for _ in range(5)])
        losses[amp] = (first, last)
        assert tr.model.field.density.dtype == torch.float32 and tr.model.field.colour.dtype == torch.float32
    assert losses[True][0] != losses[False][0]  # autocast did something
    for amp, (first, last) in losses.items():
        assert last < 0.7 * np.mean(first), (amp, losses)
    assert losses[True][1] < 1.3 * losses[False][1], losses


def test_device_resolution_and_ray_batch():
    assert resolve_device("cpu").type == "cpu"
    with pytest.raises(ValueError, match="unknown device"):
        resolve_device("gpu0")
    with pytest.raises(ValueError, match="cpu or cuda"):
        resolve_device("meta")
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="no CUDA GPU"):
            resolve_device("cuda")
    assert rays_per_step_for(torch.device("cpu")) == 4096
    gpu = torch.device("cuda")
    assert rays_per_step_for(gpu, free_bytes=70 * 2**30) == 65536  # an H100's worth: capped
    assert rays_per_step_for(gpu, free_bytes=3 * 2**30) == 8192
    assert rays_per_step_for(gpu, free_bytes=1 * 2**30) == 8192  # floor


def test_cli_refuses_a_missing_gpu_clearly(tiny_blender, tmp_path, capsys):
    if torch.cuda.is_available():
        pytest.skip("a GPU is here")
    from flynerf.ground.nerf.cli import main

    with pytest.raises(SystemExit, match="no CUDA GPU"):
        main(["train", str(tiny_blender), "--out", str(tmp_path / "run"), "--steps", "1", "--device", "cuda"])
    assert not (tmp_path / "run").exists()
    with pytest.raises(SystemExit, match="at least 1"):
        main(["train", str(tiny_blender), "--out", str(tmp_path / "run"), "--steps", "1", "--rays-per-step", "0"])
    with pytest.raises(SystemExit, match="nerf.inner_share must lie strictly between 0 and 1"):
        main(["train", str(tiny_blender), "--out", str(tmp_path / "run"), "--steps", "1", "--set", "nerf.inner_share=1"])
    with pytest.raises(SystemExit, match="nerf.model.sky_profile must be 0"):
        main(["train", str(tiny_blender), "--out", str(tmp_path / "run"), "--steps", "1", "--set", "nerf.model.sky_profile=1"])
    with pytest.raises(SystemExit, match="--set nerf.inner_shares: no such setting; did you mean nerf.inner_share"):
        main(["train", str(tiny_blender), "--out", str(tmp_path / "run"), "--steps", "1", "--set", "nerf.inner_shares=1"])
    assert not (tmp_path / "run").exists()
