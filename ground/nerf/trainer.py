"""Training: a model, its optimisers and a dataset's training rays; a time or step budget,
progressive grids, checkpoints into a run folder (:mod:`.runfolder`)."""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from pathlib import Path

import torch

from .carve import carve_vertices, carved_cells
from .config import TrainConfig
from .data import NerfDataset
from .device import rays_per_step_for, resolve_device
from .model import NerfModel, SceneNorm
from .optim import GridAdam
from .presets import apply_preset
from .scene import scene_norm_for
from .trainrays import TrainingRays

__all__ = ["Trainer"]


class Trainer:
    """Owns the model, its optimisers and the training rays of one dataset."""

    def __init__(self, ds: NerfDataset, cfg: TrainConfig = TrainConfig(), norm: SceneNorm | None = None,
                 log=None):
        self.ds = ds
        cfg = apply_preset(cfg, ds)
        self.device = resolve_device(cfg.device)
        if cfg.rays_per_step is None:
            cfg = dataclasses.replace(cfg, rays_per_step=rays_per_step_for(self.device))
        self.cfg = cfg
        self.amp = self.device.type == "cuda" if cfg.mixed_precision is None else bool(cfg.mixed_precision)
        self.log = log or (lambda msg: print(msg, file=sys.stderr))
        torch.manual_seed(cfg.seed)
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.norm = norm or scene_norm_for(ds, cfg.inner_share)
        mcfg = cfg.model
        if ds.fmt == "blender" and mcfg.appearance:
            mcfg = dataclasses.replace(mcfg, appearance=False)  # synthetic: no exposure changes
        self.model = NerfModel(mcfg, self.norm, len(ds.train_idx), ds.background, device=self.device)
        self.step = 0
        self.elapsed_s = 0.0
        self.level = 0
        # rays drawn from each training image (on the CPU, as the sampler's generator)
        self.drawn = torch.zeros(len(ds.train_idx), dtype=torch.float64, device="cpu")
        # set by whoever grows the run while its images arrive (a survey; not saved with it)
        self.lr_scale = 1.0  #: the grid's learning rates scaled by this
        self.max_level: int | None = None  #: the grid's resolution schedule stops at this level
        #: with a step budget, the learning-rate decay runs from this step to the budget's end (a
        #: grown run's decay starts again once every frame is in; saved with the run)
        self.decay_from = 0
        # the memory checked once, for the most rays the run will reach (eight after the warm-up)
        self._rays(self._sub_rays_at(0.0), check_sub=self._sub_rays_at(1.0))
        self._make_optim()
        self.carved_vertices = None
        if cfg.carve and ds.background is not None:
            self._carve()

    def _rays(self, n_sub: int | None, check_sub: int | None = None) -> None:
        """The training rays, anti-aliased with ``n_sub`` sub-pixel rays (None: not anti-aliased);
        ``check_sub``: refuse them unless that many would fit (see :class:`TrainingRays`)."""
        contrast = self.model.cfg.antialias_contrast
        self.rays = TrainingRays(self.ds, self.device, None if n_sub is None else (n_sub, contrast), self.log,
                                 check_sub=check_sub)
        self._ranges = tuple(t.cpu() for t in self.rays.image_ranges())

    def _sub_rays_at(self, frac: float) -> int | None:
        """The sub-pixel rays a step at ``frac`` of the budget trains with (None: no anti-aliasing):
        the model's, after ``cfg.antialias_warmup`` of the budget on four where it has eight."""
        mc = self.model.cfg
        if not mc.antialias:
            return None
        return 4 if mc.antialias_rays > 4 and frac < self.cfg.antialias_warmup else mc.antialias_rays

    def _draw(self, frac: float) -> torch.Tensor:
        """A step's pixel numbers, on the sampler's device: uniform over every training pixel
        while each image has had about its share of the rays (its pixels' share); else half
        of them uniform and half to the images behind their share of the whole budget's rays,
        in proportion to what each still needs (images added by :meth:`grow`)."""
        n_rays = self.cfg.rays_per_step
        first, count = self._ranges
        share = count.double() / count.sum()
        due = self.drawn.sum() * share
        # (a uniform draw strays by about sqrt(due): eight of those and a step's share are not owed)
        if not self.cfg.balance_images or not bool((due - self.drawn > n_rays * share + 8 * due.sqrt()).any()):
            return torch.randint(0, len(self.rays), (n_rays,), generator=self.gen, device=self.gen.device)
        left = self.step * (1 - frac) / frac if frac > 0 else 1.0  # steps still to come
        need = ((self.drawn.sum() + max(left, 1.0) * n_rays) * share - self.drawn).clamp(min=0)
        j = torch.multinomial(share + need / need.sum(), n_rays, replacement=True, generator=self.gen)
        u = torch.rand(n_rays, generator=self.gen, dtype=torch.float64, device=self.gen.device)
        return first[j] + torch.minimum((u * count[j]).long(), count[j] - 1)

    def _make_optim(self) -> None:
        m = self.model
        self.opt_grid = GridAdam(m.field, self.cfg.lr_grid, self.cfg.lr_colour,
                                 tv_density=self.cfg.tv_density or 0.0, tv_colour=self.cfg.tv_colour or 0.0)
        self._make_small_optim()

    def _make_small_optim(self) -> None:
        m = self.model
        self.opt_small = torch.optim.Adam([m.env, m.sky, m.appearance, *m.ground], lr=self.cfg.lr_small)
        self.opt_pose = torch.optim.Adam([m.pose_delta], lr=self.cfg.lr_pose)

    def grow(self, ds: NerfDataset) -> int:
        """Go on training on ``ds``: the images trained on so far, in the same order, and new ones
        after them (a survey's frames as they arrive). The scene's frame stays (it must come from
        a declared scene box, not the cameras); the grid and its optimiser's moments go on; the
        new images' per-image terms start at zero and the small optimisers start over with the
        grown tensors. Returns the number of images added."""
        old = [self.ds.names[i] for i in self.ds.train_idx] if self.ds.names else []
        new = [ds.names[i] for i in ds.train_idx] if ds.names else []
        if not old or new[: len(old)] != old:
            raise ValueError("a grown dataset must hold the images trained on so far, first and in the same order")
        if ds.scene_box is None:
            raise ValueError("growing needs a declared scene box: a frame from the cameras would move as they arrive")
        if self.cfg.carve and ds.background is not None:
            raise ValueError("growing a carved (object) run is not supported: carve once, on every view")
        added = len(new) - len(old)
        if added == 0:
            return 0
        self.ds = ds
        self._rays(self.rays.n_sub)
        self.drawn = torch.cat([self.drawn, torch.zeros(added, dtype=torch.float64, device="cpu")])
        m = self.model
        with torch.no_grad():
            for name in ("appearance", "pose_delta"):
                t = getattr(m, name)
                grown = torch.zeros((len(new), *t.shape[1:]), device=t.device, dtype=t.dtype)
                grown[: len(old)] = t.detach()
                setattr(m, name, torch.nn.Parameter(grown))
        self._make_small_optim()
        return added

    def _carve(self, previous: torch.Tensor | None = None) -> None:
        """Carve at the field's resolution; with the coarser ``previous`` carving, only the
        vertices near what it left uncarved are tested again."""
        t0 = time.perf_counter()
        f = self.model.field
        pts = self.norm.to_world(self.norm.grid_to_norm(f.vertex_positions().cpu()))  # bounded: no contraction
        tr = self.ds.train_idx
        todo = torch.ones(len(pts), dtype=torch.bool, device=pts.device)
        if previous is not None:
            keep = torch.nn.functional.max_pool3d((~previous).float()[None, None], 3, stride=1, padding=1)
            keep = torch.nn.functional.interpolate(keep, size=(f.res,) * 3, mode="nearest")[0, 0]
            todo = keep.view(-1) > 0.5
        carved = torch.ones(len(pts), dtype=torch.bool, device=pts.device)
        carved[todo] = carve_vertices(self.ds.images[tr], self.ds.cam2world[tr], [self.ds.intrinsics[i] for i in tr],
                                      self.ds.background, pts[todo], self.cfg.carve_min_views)
        self.carved_vertices = carved.view(f.res, f.res, f.res)
        self.model.occupancy.carved = carved_cells(self.carved_vertices).to(self.device)
        self.model.update_occupancy()
        self.log(f"carved {float(self.carved_vertices.float().mean()):.1%} of the grid in {time.perf_counter() - t0:.1f} s")

    def upsample(self, res: int) -> None:
        m = self.model
        m.field.upsample(res)
        occ = m.occupancy
        m.occupancy = type(occ)(res, m.field.bound, self.device)
        self._make_optim()
        if self.carved_vertices is not None:
            self._carve(self.carved_vertices)
        m.update_occupancy()

    def train_step(self, frac: float, decay_frac: float | None = None) -> tuple[float, int]:
        """One step at ``frac`` of the budget; the learning rates decayed by ``decay_frac`` of
        their schedule (``frac`` if None)."""
        m = self.model
        m.train()
        # drawn on the CPU from the seeded generator on every device, then moved
        rays = self.rays
        drawn = self._draw(frac)
        self.drawn += torch.bincount(torch.searchsorted(self._ranges[0], drawn, right=True) - 1,
                                     minlength=len(self.drawn))
        idx = drawn.to(self.device)
        n_edge = 0
        if rays.sub_slot is not None:
            # the anti-aliased pixels go last; after every pixel's ray come their sub-pixel rays
            slot = rays.sub_slot[idx]
            edge = slot >= 0
            idx = torch.cat([idx[~edge], idx[edge]])
            n_edge, k = int(edge.sum()), rays.n_sub
        o, d, target, img = rays.gather(idx)
        if n_edge:
            e = len(idx) - n_edge
            o = torch.cat([o, o[e:].repeat_interleave(k, 0)])
            d = torch.cat([d, rays.sub_d[slot[edge]].reshape(-1, 3)])
            img = torch.cat([img, img[e:].repeat_interleave(k)])
        refining = m.cfg.pose_refine and frac >= self.cfg.pose_refine_from
        m.pose_delta.requires_grad_(refining)  # until the cameras learn, their rays need no gradient
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.amp):
            out = m(o, d, img, jitter=self.gen)
        rgb = out.rgb.float()
        if n_edge:  # an anti-aliased pixel: the mean of its centre ray and its sub-pixel rays
            n = len(idx)
            sub = rgb[n:].view(n_edge, k, 3)
            rgb = torch.cat([rgb[: n - n_edge], (rgb[n - n_edge : n] + sub.sum(1)) / (k + 1)])
        loss = torch.mean((rgb - target) ** 2)
        total = loss
        if (self.cfg.distortion or 0.0) > 0 and out.distortion is not None:
            total = total + self.cfg.distortion * out.distortion.mean()
        if m.cfg.appearance:
            total = total + self.cfg.appearance_reg * (m.appearance_of(img) ** 2).mean()
        self.opt_small.zero_grad(set_to_none=True)
        self.opt_pose.zero_grad(set_to_none=True)
        total.backward()
        f = frac if decay_frac is None else decay_frac
        decay = self.cfg.lr_final_ratio ** min(max(f, 0.0), 1.0) * self.lr_scale
        self.opt_grid.lr_density = self.cfg.lr_grid * decay
        self.opt_grid.lr_colour = self.cfg.lr_colour * decay
        self.opt_grid.step()
        self.opt_small.step()
        if refining:
            self.opt_pose.param_groups[0]["lr"] = self.cfg.lr_pose * decay
            self.opt_pose.step()
            with torch.no_grad():  # centred: a turn or shift of every camera at once moves the world's frame
                m.pose_delta -= m.pose_delta.mean(0)
        self.step += 1
        if self.step >= 2 * self.cfg.occupancy_every and self.step % self.cfg.occupancy_every == 0:
            m.update_occupancy()
        return float(loss.detach()), out.n_samples

    def fit(self, seconds: float | None = None, steps: int | None = None, progress: bool = True,
            checkpoint_dir: Path | None = None, checkpoint_every_s: float = 60.0,
            should_stop=None) -> dict:
        """Train until the time or step budget is used (counting what a resumed run used), or
        until ``should_stop()`` is true (checked each step; the checkpoint is written then).

        With a step budget the schedule (learning-rate decay, grid upsampling) follows the steps
        alone and ``seconds``, if given, only stops the run early: so the same seed, data and
        steps train the same model on a quiet machine and a busy one. (When the schedule ran on
        whichever budget was further along, the first seconds — compilation, a slow first step —
        put the time ahead of the steps, and two runs of one survey, the same images and poses
        and 400 steps each, trained different NeRFs.) With only a time budget it follows the time."""
        if seconds is None and steps is None:
            raise ValueError("give a time budget (seconds) or a step budget (steps)")
        from .runfolder import save_run  # (it builds trainers: imported here, not above)
        sched = self.model.cfg.field.res_schedule
        ups = self.model.cfg.field.upsample_at
        t_start = time.perf_counter() - self.elapsed_s
        last_ckpt = time.perf_counter()
        bar = _Progress(progress)
        ema = None
        samples, run_steps, step_s = 0, 0, time.perf_counter()
        while True:
            now = time.perf_counter()
            self.elapsed_s = now - t_start
            frac = self.step / steps if steps else self.elapsed_s / seconds
            if frac >= 1.0 or (seconds and self.elapsed_s >= seconds) or (should_stop is not None and should_stop()):
                break
            while (self.level < len(ups) and self.level + 1 < len(sched) and frac >= ups[self.level]
                   and (self.max_level is None or self.level < self.max_level)):
                self.level += 1
                self.upsample(sched[self.level])
            if (n_sub := self._sub_rays_at(frac)) != self.rays.n_sub:
                self._rays(n_sub)
            decay_frac = ((self.step - self.decay_from) / (steps - self.decay_from)
                          if steps and 0 < self.decay_from < steps else None)
            loss, n_samples = self.train_step(frac, decay_frac)
            samples += n_samples
            run_steps += 1
            ema = loss if ema is None else 0.9 * ema + 0.1 * loss
            if bar.due():
                rps = self.cfg.rays_per_step * self.step / max(self.elapsed_s, 1e-9)
                bar.show(f"step {self.step} {self.elapsed_s:5.0f}s loss {ema:.5f} psnr {-10 * math.log10(max(ema, 1e-10)):5.2f} "
                         f"rays/s {rps:7.0f} samples/ray {n_samples / self.cfg.rays_per_step:5.1f} res {self.model.field.res}")
            if checkpoint_dir is not None and time.perf_counter() - last_ckpt > checkpoint_every_s:
                save_run(checkpoint_dir, self)
                last_ckpt = time.perf_counter()
        bar.done()
        if checkpoint_dir is not None:
            save_run(checkpoint_dir, self)
        step_s = time.perf_counter() - step_s
        return {"steps": self.step, "train_s": round(self.elapsed_s, 2), "res": self.model.field.res,
                "samples_per_ray": round(samples / max(run_steps * self.cfg.rays_per_step, 1), 1),
                "s_per_step": round(step_s / run_steps, 4) if run_steps else None}


class _Progress:
    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.last = 0.0

    def due(self) -> bool:
        return self.enabled and time.perf_counter() - self.last > 1.0

    def show(self, text: str) -> None:
        self.last = time.perf_counter()
        print(f"\r{text}", end="", file=sys.stderr, flush=True)

    def done(self) -> None:
        if self.enabled:
            print(file=sys.stderr)
