"""A resumed run is the run it continues: stopped at step k (checkpoint written) and resumed,
it ends with the weights of a run never stopped — the optimisers' moments, the schedulers'
step and the ray sampler's state travel in the checkpoint, across a grid upsampling and the
occupancy updates."""

import dataclasses

import pytest
import torch

from flynerf.ground.nerf.data import load_dataset
from flynerf.ground.nerf.runfolder import resume
from flynerf.ground.nerf.trainer import Trainer

from .test_training import CFG

STEPS = 120


def _weights(tr):
    m = tr.model
    return {"density": m.field.density.detach().clone(), "colour": m.field.colour.detach().clone(),
            "env": m.env.detach().clone(), "appearance": m.appearance.detach().clone()}


# stopped before and after the upsampling at 40% (step 48); with eight sub-pixel rays, stopped
# in the warm-up on four and resumed across the move to eight at 50% (step 60)
@pytest.mark.parametrize("stop_at, n_sub", [(30, 4), (70, 4), (50, 8)])
def test_a_run_stopped_and_resumed_ends_where_one_never_stopped_does(tiny_blender, tmp_path, stop_at, n_sub):
    torch.set_num_threads(2)
    ds = load_dataset(tiny_blender)
    cfg = dataclasses.replace(CFG, occupancy_every=8, antialias_warmup=0.5,
                              model=dataclasses.replace(CFG.model, antialias_rays=n_sub))
    whole = Trainer(ds, cfg, log=lambda m: None)
    whole.fit(steps=STEPS, progress=False)
    first = Trainer(ds, cfg, log=lambda m: None)
    first.fit(steps=STEPS, progress=False, checkpoint_dir=tmp_path / "run", should_stop=lambda: first.step >= stop_at)
    assert first.step == stop_at
    logs = []
    second = resume(tmp_path / "run", ds, log=logs.append)
    assert second.step == stop_at and not any("fresh moments" in m for m in logs)
    second.fit(steps=STEPS, progress=False)
    assert second.step == whole.step == STEPS and second.model.field.res == whole.model.field.res
    assert second.rays.n_sub == whole.rays.n_sub == n_sub
    a, b = _weights(whole), _weights(second)
    for k in a:
        assert torch.allclose(a[k], b[k], atol=1e-5, rtol=1e-4), (k, float((a[k] - b[k]).abs().max()))
    assert torch.equal(whole.model.occupancy.occ.cpu(), second.model.occupancy.occ.cpu())


def test_a_restarted_decay_starts_at_the_full_rate_and_travels_with_the_run(tiny_blender, tmp_path):
    """A grown run's decay starts again once every frame is in (``decay_from``): the step after
    it trains at the full learning rate, and a run stopped later resumes on the same schedule."""
    torch.set_num_threads(2)
    ds = load_dataset(tiny_blender)
    cfg = dataclasses.replace(CFG, occupancy_every=8)

    def restarted():
        tr = Trainer(ds, cfg, log=lambda m: None)
        tr.fit(steps=STEPS, progress=False, should_stop=lambda: tr.step >= 60)
        decayed = tr.opt_grid.lr_density
        tr.decay_from = 60
        tr.fit(steps=STEPS, progress=False, should_stop=lambda: tr.step >= 61)
        return tr, decayed

    whole, decayed = restarted()
    assert decayed < 0.5 * cfg.lr_grid and whole.opt_grid.lr_density == pytest.approx(cfg.lr_grid)
    whole.fit(steps=STEPS, progress=False)
    assert whole.opt_grid.lr_density == pytest.approx(cfg.lr_grid * cfg.lr_final_ratio ** ((STEPS - 61) / (STEPS - 60)))
    first, _ = restarted()
    first.fit(steps=STEPS, progress=False, checkpoint_dir=tmp_path / "run", should_stop=lambda: first.step >= 90)
    second = resume(tmp_path / "run", ds, log=lambda m: None)
    assert second.step == 90 and second.decay_from == 60
    second.fit(steps=STEPS, progress=False)
    a, b = _weights(whole), _weights(second)
    for k in a:
        assert torch.allclose(a[k], b[k], atol=1e-5, rtol=1e-4), (k, float((a[k] - b[k]).abs().max()))
