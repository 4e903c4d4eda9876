"""Training: rays from a dataset, a time or step budget, progressive grids, checkpoints.

A run folder holds ``config.json`` (plain JSON: the model and training settings, the scene
normalisation, where the run is) and ``checkpoint.pt`` (a flat dict of tensors, loaded with
``weights_only=True``: no pickled classes). ``train`` resumes from a run folder that has them.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from flynerf.ground.settings import flatten
from flynerf.shared import geometry

from .carve import carve_vertices, carved_cells
from .data import NerfDataset
from .field import FieldConfig
from .model import ModelConfig, NerfModel, SceneNorm
from .optim import GridAdam
from .sampler import SamplerConfig
from .trainrays import TrainingRays

__all__ = ["TrainConfig", "Trainer", "apply_preset", "resolve_device", "rays_per_step_for", "recipe", "RECIPE_SKIP", "upright_z_up", "scene_norm_for", "save_run", "load_run", "resume", "warm_start"]


@dataclass(frozen=True)
class TrainConfig:
    model: ModelConfig = ModelConfig()
    rays_per_step: int | None = None
    """rays a step; None = sized from the device (:func:`rays_per_step_for`: 4096 on a CPU)"""
    lr_grid: float = 3.0
    """learning rate of the density grid"""
    lr_colour: float = 1.0
    """learning rate of the SH colour grid"""
    lr_final_ratio: float = 0.1
    """the grid learning rate decays exponentially to this fraction over the budget"""
    tv_density: float = 0.02
    """total-variation diffusion step on the touched density vertices (0 = off, < 1/6)"""
    tv_colour: float = 0.005
    """total-variation diffusion step on the touched colour vertices"""
    distortion: float | None = None
    """weight of the distortion loss (mip-NeRF 360's; :func:`.volume.distortion`, distances in
    normalised units, inside the box of interest); 0 = off, None = by preset (see
    :func:`apply_preset`: 0.01 for objects, off for scenes)"""
    lr_small: float = 0.01
    """learning rate of the environment map and appearance terms"""
    lr_pose: float = 5e-4
    inner_share: float = 0.5
    """unbounded scenes: the share of the grid's vertices, along each axis, given to the box
    of interest; the contracted world beyond it gets the rest (:class:`.model.SceneNorm`)"""
    occupancy_every: int = 16
    carve: bool = True
    """carve empty space where views see the declared background (only if one is declared)"""
    carve_min_views: int = 2
    appearance_reg: float = 0.1
    """weight of the squared per-image colour transforms (centred; see :mod:`.model`). Left
    weak they absorb what the field gets wrong instead of what the camera did: the tower_yard
    demo's flight II (seed 1, a sim camera with fixed exposure, warm start 60 s) scored
    held-out 10% PSNR 16.22 dB at 0.01, 17.29 at 0.1, 17.65 at 1.0 and 17.68 with no
    transforms (views from above: 25.7 / 26.2 / 26.5 / 26.5 dB; the survey's low views had
    tinted the ground blue), while courtyard and monument moved by under 0.3 dB. 0.1 still
    lets a real camera's exposure through (frames 25 % darker: their transforms take a 0.79
    ratio of it, 0.75 being all; ``test_appearance_absorbs_an_exposure_change``)"""
    seed: int = 0
    """the rays drawn and the sample jitter. On a CPU the same seed, data and step budget train
    the same model, bit for bit, on a machine with the same thread count
    (``test_the_same_seed_and_steps_train_the_same_model``); a time budget does not (the
    steps it buys vary with the machine's load)"""
    device: str = "cpu"
    """'cpu', 'cuda' or 'cuda:N' (the torch backend runs there; the numba kernels are CPU-only)"""
    mixed_precision: bool | None = None
    """autocast the forward pass to bfloat16 (None = on CUDA only). The grid tables, their Adam
    moments and the compositing sums stay float32 / float64: what autocast changes in this
    MLP-free engine is the per-sample arithmetic it covers (SH products, appearance
    transforms); measured on CPU for correctness only — no GPU has run it yet"""
    preset: str = "auto"
    """'auto': the object preset for datasets that declare a background, else 'scene';
    'object' / 'scene' force one; 'none' uses these fields as they are"""

    def __post_init__(self):
        if not 0.0 < self.inner_share < 1.0:
            raise ValueError(f"inner_share must lie strictly between 0 and 1 (a share of the grid), got {self.inner_share!r}")
        if self.rays_per_step is not None and self.rays_per_step < 1:
            raise ValueError(f"rays_per_step must be at least 1, got {self.rays_per_step}")
        if self.distortion is not None and not self.distortion >= 0:
            raise ValueError(f"distortion must be >= 0 (0: off), got {self.distortion}")
        if self.preset not in ("auto", "object", "scene", "none"):
            raise ValueError(f"preset must be auto, object, scene or none, got {self.preset!r}")


#: what says where and how fast a NeRF trains, not what it is
RECIPE_SKIP = ("seed", "device", "rays_per_step", "mixed_precision", "model.field.backend")


def recipe(cfg: TrainConfig) -> dict:
    """A NeRF recipe as dotted paths (``model.sky_profile``: :func:`flynerf.ground.settings.flatten`),
    less :data:`RECIPE_SKIP`: what an evaluator's card records and a mission compares with."""
    return {k: v for k, v in flatten(cfg).items() if k not in RECIPE_SKIP}


def apply_preset(cfg: TrainConfig, ds: NerfDataset) -> TrainConfig:
    """Settings by kind of capture, chosen on measurements (2-core CPU, 180 s):

    * **object** (declared background, carved): 1-voxel steps and no TV — the carving already
      removes the ambiguity (totem, Blender format: 30.1 dB vs 25.2 dB with the scene preset);
    * **scene** (unknown background, contracted, few views): 2-voxel steps and TV diffusion
      against floaters (courtyard, 60 views at 128x96: 25.2 dB vs 15.5 dB without them). The
      2 voxels are those of a box given half the grid: with ``inner_share`` s the step is 4 s
      of the box's finer voxels, the same length in the scene, so a larger share buys finer
      cells, not more samples. Flight I of the three demo missions (1000 steps, held-out 10% /
      mean PSNR) at share 0.75: 2 fine voxels monument 17.15 / 19.60 dB in 90 s, courtyard
      20.21 / 24.93; 3 fine voxels (this rule) 17.28 / 19.52 in 81 s, 20.48 / 24.92 in 77 s.

    The distortion loss (unless ``distortion`` is set) is 0.01 for objects and off for scenes
    (``flynerf bench nerf``, 2-core CPU): totem 600 s 30.15 dB and 31.3 views/s with it against
    29.78 dB and 15.1 views/s without (its weights gather on one surface, so renders stop early);
    180 s 30.25 against 30.14-30.17. On courtyard at 180 s it cost 3.8 dB (24.93 against 28.75):
    over a contracted background it pulls the sky's density onto the nearest surface.

    Anti-aliasing (``ModelConfig.antialias``, unless set) is on for objects: at 100x100 the
    totem's silhouette band held half of the held-out squared error; totem 600 s 31.22 dB with
    it (4 sub-pixel rays) against 30.15 dB. Off for scenes: courtyard 180 s 28.74 dB with it
    against 28.69 dB, at fewer steps, and the shipped evaluator learnt from renders without it.

    The totem figures above were measured on its earlier dataset of one sample per pixel; on
    today's (each pixel the mean of 4x4 samples, as Blender's are: :mod:`flynerf.sim.blender`)
    the object preset reaches 35.97 dB at 180 s, 33.22 dB with anti-aliasing off.

    **Open sky, by the capture** (``SamplerConfig.open_sky`` None, the default of
    :class:`TrainConfig`): on for a scene without a declared box whose training cameras
    stand upright in a z-up frame (:func:`upright_z_up`; instant-ngp's ``colmap2nerf`` turns
    its frame so), with the distortion loss at 0.01 (unless set): the environment map then
    holds the sky, and the distortion loss clears the fog in the air that the region of
    interest holds about the cameras. Handheld walks (:mod:`flynerf.sim.phone`, 60 views at
    240x180, 180 s): ``phone:monument`` 17.6 -> 18.6 dB, 5.2 -> 13.8 views/s; around courtyard
    at 11 m 17.9 -> 20.1 dB, 5.4 -> 12.2 views/s, where the open sky alone gave 19.4 dB and
    the distortion loss alone nothing (0.002: 17.9 dB). Off otherwise: a declared box (the
    simulator's datasets; the mission sets it itself) or a frame whose up is not z (a
    nerfstudio ``transforms.json`` keeps COLMAP's frame, which nerfstudio turns upright only
    when it loads it).
    """
    kind = cfg.preset
    if kind == "none":
        return cfg
    if kind == "auto":
        kind = "object" if ds.background is not None else "scene"
    step, tv_d, tv_c, dist = (1.0, 0.0, 0.0, 0.01) if kind == "object" else (2.0, 0.02, 0.005, 0.0)
    if kind == "scene" and ds.background is None:  # contracted: the step stays 2 voxels of a half-grid box
        step *= cfg.inner_share / 0.5
    aa = (kind == "object") if cfg.model.antialias is None else cfg.model.antialias
    sky = cfg.model.sampler.open_sky
    if sky is None:
        sky = bool(kind == "scene" and ds.background is None and ds.scene_box is None and upright_z_up(ds))
        if sky:
            dist = 0.01
    model = dataclasses.replace(cfg.model, sampler=dataclasses.replace(cfg.model.sampler, step_ratio=step, open_sky=sky),
                                antialias=aa)
    return dataclasses.replace(cfg, model=model, tv_density=tv_d, tv_colour=tv_c, preset="none",
                               distortion=dist if cfg.distortion is None else cfg.distortion)


def upright_z_up(ds: NerfDataset, max_tilt_deg: float = 30.0) -> bool:
    """Whether the training cameras' image-up directions agree, on average within
    ``max_tilt_deg`` of +z: a capture held upright (a phone walk, a drone's gimbal) in a
    frame whose z is up. Views looking straight down have no up of their own and do not count
    against it unless they are all there is."""
    c2w = ds.cam2world[ds.train_idx]
    up = -c2w[:, :3, 1]  # OpenCV: y points down the image
    level = np.abs(c2w[:, 2, 2]) < 0.9  # optical axis not near vertical
    if level.sum() < max(1, len(up) // 4):
        return False
    m = up[level].mean(0)
    n = float(np.linalg.norm(m))
    return bool(n > 0.8 and m[2] / n > math.cos(math.radians(max_tilt_deg)))


def resolve_device(name: str) -> torch.device:
    """The torch device for ``name``, with a clear error where it is not there."""
    try:
        dev = torch.device(name)
    except RuntimeError as e:
        raise ValueError(f"unknown device {name!r} (use cpu, cuda or cuda:N): {e}") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"device {name!r} asked for, but this torch build sees no CUDA GPU "
                             f"(torch {torch.__version__}, CUDA {torch.version.cuda or 'not built in'})")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ValueError(f"device {name!r}: only {torch.cuda.device_count()} CUDA device(s)")
    elif dev.type != "cpu":
        raise ValueError(f"device {name!r}: the NeRF engine runs on cpu or cuda")
    return dev


def rays_per_step_for(device: torch.device, free_bytes: int | None = None) -> int:
    """Rays a training step, from the device: 4096 on a CPU (two cores: ~0.04 s a step at the
    object preset); on a GPU one ray per 256 KiB of free memory (a ray of a few hundred samples
    and its autograd buffers takes well under that), a power of two in [8192, 65536]."""
    if device.type == "cpu":
        return 4096
    if free_bytes is None:
        free_bytes, _ = torch.cuda.mem_get_info(device)
    n = max(8192, min(65536, free_bytes // (256 * 1024)))
    return 1 << (int(n).bit_length() - 1)


def scene_norm_for(ds: NerfDataset, inner_share: float = 0.5) -> SceneNorm:
    """Where the scene is: the declared box, else the point the cameras look at.

    Bounded (no contraction) exactly when the dataset declares its background: then nothing
    but the object is there, and the box is what the views' field of view holds about that
    point. Otherwise the box is the region of interest and everything beyond it is contracted;
    without a declared box it holds every camera as well (as nerfstudio's and mip-NeRF 360's
    normalisations do), so that what stands near the cameras — the arches a person walks past,
    a room's walls behind them — is not squeezed into the few cells of the contracted shell.
    Measured on handheld walks (:mod:`flynerf.sim.phone`, instant-ngp format, 60 views at
    240x180, 2-core CPU, 180 s): around monument's plinth past its arches (``phone:monument``)
    11.7 dB with a box of the views' field of view only, 17.6 dB with the cameras in it;
    around the outside of courtyard's walls at 11 m, 18.0 dB against 17.9 dB.
    """
    contracted = ds.background is None
    c2w = ds.cam2world[ds.train_idx]
    if ds.scene_box is not None:
        lo, hi = ds.scene_box
        half = (hi - lo) / 2 + 0.05 * float((hi - lo).max())
        scale = float(half.max())
        return SceneNorm(tuple(float(x) for x in (lo + hi) / 2), scale, contracted,
                         tuple(float(x) for x in half / scale), inner_share)
    origins = c2w[:, :3, 3]
    center = geometry.nearest_point_to_lines(origins, c2w[:, :3, 2])
    dist = float(np.median(np.linalg.norm(origins - center, axis=1)))
    k = ds.intrinsics[0]
    half_fov = math.atan(0.5 * max(k.width / k.fx, k.height / k.fy))
    half = dist * math.sin(half_fov) * 1.1
    if contracted:
        half = max(half, 1.05 * float(np.abs(origins - center).max()))
    return SceneNorm(tuple(float(x) for x in center), half, contracted, inner_share=inner_share)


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
        self._rays()
        self._make_optim()
        self.carved_vertices = None
        if cfg.carve and ds.background is not None:
            self._carve()

    def _rays(self) -> None:
        mc = self.model.cfg
        self.rays = TrainingRays(self.ds, self.device, (mc.antialias_rays, mc.antialias_contrast) if mc.antialias else None,
                                 self.log)

    def _make_optim(self) -> None:
        m = self.model
        self.opt_grid = GridAdam(m.field, self.cfg.lr_grid, self.cfg.lr_colour,
                                 tv_density=self.cfg.tv_density, tv_colour=self.cfg.tv_colour)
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
        self._rays()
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

    def train_step(self, frac: float) -> tuple[float, int]:
        m = self.model
        m.train()
        # drawn on the CPU from the seeded generator on every device, then moved
        rays = self.rays
        idx = torch.randint(0, len(rays), (self.cfg.rays_per_step,), generator=self.gen,
                            device=self.gen.device).to(self.device)
        n_edge = 0
        if rays.sub_slot is not None:
            # the anti-aliased pixels go last; after every pixel's ray come their sub-pixel rays
            slot = rays.sub_slot[idx]
            edge = slot >= 0
            idx = torch.cat([idx[~edge], idx[edge]])
            n_edge, k = int(edge.sum()), rays.sub_d.shape[1]
        o, d, target, img = rays.gather(idx)
        if n_edge:
            e = len(idx) - n_edge
            o = torch.cat([o, o[e:].repeat_interleave(k, 0)])
            d = torch.cat([d, rays.sub_d[slot[edge]].reshape(-1, 3)])
            img = torch.cat([img, img[e:].repeat_interleave(k)])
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
        decay = self.cfg.lr_final_ratio ** min(max(frac, 0.0), 1.0)
        self.opt_grid.lr_density = self.cfg.lr_grid * decay
        self.opt_grid.lr_colour = self.cfg.lr_colour * decay
        self.opt_grid.step()
        self.opt_small.step()
        if m.cfg.pose_refine:
            self.opt_pose.step()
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
            while self.level < len(ups) and self.level + 1 < len(sched) and frac >= ups[self.level]:
                self.level += 1
                self.upsample(sched[self.level])
            loss, n_samples = self.train_step(frac)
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


# ----------------------------------------------------------------------------- run folders


def _cfg_to_json(cfg: TrainConfig) -> dict:
    return dataclasses.asdict(cfg)


def _cfg_from_json(d: dict) -> TrainConfig:
    m = d["model"]
    f = FieldConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in m["field"].items()})
    model = ModelConfig(field=f, sampler=SamplerConfig(**m["sampler"]),
                        **{k: v for k, v in m.items() if k not in ("field", "sampler")})
    return TrainConfig(model=model, **{k: v for k, v in d.items() if k != "model"})


#: the learned tensors that belong to one training image each (a warm start maps them by image name)
PER_IMAGE = ("appearance", "pose_delta")


def _learned(m: NerfModel) -> dict:
    """Every learned tensor of a model, by its name in a checkpoint (the far ground: a list)."""
    return {"density": m.field.density, "colour": m.field.colour, "env": m.env, "sky": m.sky,
            "ground": list(m.ground), "appearance": m.appearance, "pose_delta": m.pose_delta}


def _load_learned(m: NerfModel, state: dict, reshaped_ok: tuple[str, ...] = ()) -> None:
    """Copy ``state``'s tensors into ``m`` (on its device). A tensor a run saved before it existed
    (the sky profile, the far ground) keeps the model's initial values, and so does one named in
    ``reshaped_ok`` whose shape changed (a warm start with another sky profile); any other
    shape mismatch is an error."""
    with torch.no_grad():
        for k, dst in _learned(m).items():
            src = state.get(k)
            if src is None:
                continue
            for d, t in zip(dst if isinstance(dst, list) else [dst], src if isinstance(src, list) else [src]):
                if d.shape != t.shape:
                    if k in reshaped_ok:
                        continue
                    raise ValueError(f"checkpoint tensor {k} has shape {tuple(t.shape)}, the model's is {tuple(d.shape)}")
                d.data = t.detach().to(d.device, copy=True)


def save_run(run: Path, tr: Trainer) -> None:
    run = Path(run)
    run.mkdir(parents=True, exist_ok=True)
    m = tr.model
    state = {k: [t.detach().cpu() for t in v] if isinstance(v, list) else v.detach().cpu()
             for k, v in _learned(m).items()}  # on the CPU: a checkpoint loads on any device
    state["occupancy"] = m.occupancy.occ.cpu()
    if m.occupancy.carved is not None:
        state["carved_cells"] = m.occupancy.carved.cpu()
    if tr.carved_vertices is not None:
        state["carved_vertices"] = tr.carved_vertices.cpu()
    # what makes a resumed run the run it continues: the optimisers' moments and the ray sampler's state
    state["optim"] = {"grid": tr.opt_grid.state_dict(), "small": tr.opt_small.state_dict(),
                      "pose": tr.opt_pose.state_dict()}
    state["rng"] = {"sampler": tr.gen.get_state(), "torch": torch.get_rng_state()}
    tmp = run / ".checkpoint.pt.tmp"
    torch.save(state, tmp)
    os.replace(tmp, run / "checkpoint.pt")
    body = {
        "format": "flynerf-grid-nerf/1",
        "train": _cfg_to_json(tr.cfg),
        "norm": tr.norm.to_dict(),
        "res": m.field.res,
        "level": tr.level,
        "step": tr.step,
        "elapsed_s": tr.elapsed_s,
        "n_images": len(tr.ds.train_idx),
        "images": [tr.ds.names[i] for i in tr.ds.train_idx] if tr.ds.names else [],
        "background": None if tr.ds.background is None else [float(x) for x in tr.ds.background],
        "appearance": m.cfg.appearance,
        "dataset": str(tr.ds.root),
        "load": tr.ds.load_args,
    }
    tmp = run / ".config.json.tmp"
    tmp.write_text(json.dumps(body, indent=1))
    os.replace(tmp, run / "config.json")


def load_run(run: Path, device: str = "cpu") -> tuple[NerfModel, dict]:
    """The trained model of a run folder (for rendering and export), on ``device``, and its config."""
    run = Path(run)
    if not (run / "config.json").is_file() or not (run / "checkpoint.pt").is_file():
        raise FileNotFoundError(f"{run} is not a training run (no config.json / checkpoint.pt)")
    body = json.loads((run / "config.json").read_text())
    if body.get("format") != "flynerf-grid-nerf/1":
        raise ValueError(f"{run}/config.json: unknown format {body.get('format')!r}")
    cfg = _cfg_from_json(body["train"])
    mcfg = dataclasses.replace(cfg.model, appearance=body["appearance"])
    dev = resolve_device(device)
    state = torch.load(run / "checkpoint.pt", weights_only=True, map_location="cpu")
    bg = None if body["background"] is None else np.asarray(body["background"], np.float32)
    model = NerfModel(mcfg, SceneNorm.from_dict(body["norm"]), body["n_images"], bg, res=body["res"], device=dev)
    _load_learned(model, state)
    model.occupancy.occ = state["occupancy"]
    model.occupancy.carved = state.get("carved_cells")
    model.occupancy.to(dev)
    return model, body


def resume(run: Path, ds: NerfDataset, log=None, device: str | None = None) -> Trainer:
    """A trainer that continues the run in ``run`` on ``ds`` (the same dataset), on the device
    it was trained on unless ``device`` is given (checkpoints are device-free)."""
    body = json.loads((Path(run) / "config.json").read_text())
    cfg = _cfg_from_json(body["train"])
    if device is not None:
        cfg = dataclasses.replace(cfg, device=device)
    if body["n_images"] != len(ds.train_idx):
        raise ValueError(f"{run} was trained on {body['n_images']} images, this dataset has {len(ds.train_idx)}")
    tr = Trainer(ds, cfg, SceneNorm.from_dict(body["norm"]), log=log)
    if tr.model.field.res != body["res"]:
        tr.model.field.upsample(body["res"])
    state = torch.load(Path(run) / "checkpoint.pt", weights_only=True, map_location="cpu")
    _load_learned(tr.model, state)
    occ = type(tr.model.occupancy)(tr.model.field.res, tr.model.field.bound, tr.device)
    occ.occ, occ.carved = state["occupancy"], state.get("carved_cells")
    occ.to(tr.device)
    tr.model.occupancy = occ
    tr.carved_vertices = state.get("carved_vertices")
    tr.level, tr.step, tr.elapsed_s = body["level"], body["step"], body["elapsed_s"]
    tr._make_optim()
    if "optim" in state:
        tr.opt_grid.load_state_dict(state["optim"]["grid"])
        tr.opt_small.load_state_dict(state["optim"]["small"])
        tr.opt_pose.load_state_dict(state["optim"]["pose"])
        tr.gen.set_state(state["rng"]["sampler"])
        torch.set_rng_state(state["rng"]["torch"])
    else:
        tr.log(f"{run}: saved without optimiser state (before 2026-12-22): fresh moments, the sampler seeded again")
    return tr


def warm_start(run: Path, ds: NerfDataset, cfg: TrainConfig | None = None, log=None,
               keep_image_terms: bool = True, device: str | None = None) -> Trainer:
    """A trainer on a *new* dataset (say, the survey plus extra images) that starts from the
    field of ``run``: same scene box and grid, fresh optimisers and budget. An image the run
    was trained on (same ``file_path``) keeps its per-image terms (appearance, pose
    refinement) with ``keep_image_terms``; the others start at zero (as every image does for a
    run saved before image names were recorded). Measured on the courtyard demo's flight II
    (seed 0, 280 steps): keeping them, held-out 10% PSNR 19.43 dB against 19.32 reset; drawing
    half of each step's rays from the new images instead of uniformly gave nothing (19.48,
    mean 22.61 against 22.99) and was not kept."""
    body = json.loads((Path(run) / "config.json").read_text())
    cfg = cfg or _cfg_from_json(body["train"])
    if device is not None:
        cfg = dataclasses.replace(cfg, device=device)
    tr = Trainer(ds, cfg, SceneNorm.from_dict(body["norm"]), log=log)
    model, _ = load_run(run, str(tr.device))
    if tr.model.field.res != body["res"]:
        tr.model.field.upsample(body["res"])
    old = {name: j for j, name in enumerate(body.get("images", []))}
    _load_learned(tr.model, {k: v for k, v in _learned(model).items() if k not in PER_IMAGE}, reshaped_ok=("sky",))
    with torch.no_grad():
        for j, i in enumerate(ds.train_idx):
            k = old.get(ds.names[i]) if ds.names and keep_image_terms else None
            if k is not None:
                tr.model.appearance.data[j] = model.appearance.data[k]
                tr.model.pose_delta.data[j] = model.pose_delta.data[k]
    tr.model.occupancy = model.occupancy
    sched = tr.model.cfg.field.res_schedule
    tr.level = sched.index(body["res"]) if body["res"] in sched else len(sched) - 1  # the schedule goes on from here
    tr._make_optim()
    return tr
