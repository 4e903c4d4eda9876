"""The training pixels of a dataset, their rays made as they are drawn.

A step draws a few thousand pixels; their rays come from their camera's pose and a table of
camera-frame directions per distinct camera (distortion undone once, in :func:`.rays.camera_dirs`),
and their colours from the dataset's own images. Nothing per pixel is stored beyond the images
themselves (and, where masks leave pixels out, the index of those kept), so a capture costs its
images' memory: 300 frames of 960x540 held 44 bytes a pixel more, 6.8 GB, as precomputed rays.
"""

from __future__ import annotations

import numpy as np
import torch

from . import data
from .data import DatasetError, NerfDataset
from .rays import camera_dirs, contrast_edges, subpixel_rays

__all__ = ["TrainingRays"]


class TrainingRays:
    """The pixels of ``ds``'s training images that may be trained on (masked-out ones are not),
    numbered image by image, row-major; :meth:`gather` gives the rays of any of them on
    ``device``. With ``antialias`` (sub-pixel rays, contrast) each high-contrast pixel also has
    its sub-pixel rays' directions (``sub_slot``: a pixel's row in ``sub_d``, or -1); with
    ``check_sub`` they are refused, before they are made, where that many a pixel would not fit
    in the memory left (:meth:`_check_memory`)."""

    def __init__(self, ds: NerfDataset, device: torch.device, antialias: tuple[int, float] | None = None, log=None,
                 check_sub: int | None = None):
        self.device = device
        idx = np.asarray(ds.train_idx)
        h, w = ds.hw
        self.hw = h * w
        # the images, viewed (not copied) on a CPU as (images, pixels, 3)
        self.images = torch.from_numpy(np.ascontiguousarray(ds.images).reshape(len(ds.images), h * w, 3)).to(device)
        self.image_of = torch.from_numpy(idx.astype(np.int64)).to(device)
        c2w = np.asarray(ds.cam2world, np.float64)[idx]
        self.rot = torch.from_numpy(np.ascontiguousarray(c2w[:, :3, :3])).to(device)
        self.origin = torch.from_numpy(np.ascontiguousarray(c2w[:, :3, 3])).to(device)
        tables, camera = {}, []
        for i in idx:
            k = ds.intrinsics[i]
            if k not in tables:
                dirs = camera_dirs(k)
                tables[k] = len(tables), dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)
            camera.append(tables[k][0])
        self.dirs = torch.from_numpy(np.stack([t for _, t in tables.values()])).to(device)  # (cameras, pixels, 3)
        self.camera = torch.from_numpy(np.asarray(camera, np.int64)).to(device)
        self.kept = None  # flat pixel numbers (image j's pixel p: j * H*W + p) of the pixels kept, when masks drop some
        if ds.masks is not None:
            keep = ds.masks[idx].reshape(len(idx), -1)
            if not keep.any():
                raise ValueError(f"{ds.root}: every training pixel is masked out")
            if not keep.all():
                self.kept = torch.from_numpy(np.flatnonzero(keep).astype(np.int64)).to(device)
        self.n = len(idx) * h * w if self.kept is None else len(self.kept)
        self.sub_slot, self.sub_d = None, None
        self.n_sub = None if antialias is None else antialias[0]  #: sub-pixel rays an anti-aliased pixel has
        if antialias is not None:
            self._antialias(ds, *antialias, log, check_sub)

    def __len__(self) -> int:
        return self.n

    def image_ranges(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Where each training image's pixels lie among the drawn numbers: (first, count), one
        each per image (masked-out pixels are not counted)."""
        n_img = len(self.image_of)
        if self.kept is None:
            count = torch.full((n_img,), self.hw, dtype=torch.int64, device=self.device)
        else:
            count = torch.bincount(self.kept // self.hw, minlength=n_img)
        return torch.cumsum(count, 0) - count, count

    def _flat(self, idx: torch.Tensor) -> torch.Tensor:
        return idx if self.kept is None else self.kept[idx]

    def gather(self, idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Origins, unit directions (float32), colours and training-image numbers of pixels ``idx``."""
        flat = self._flat(idx)
        j, p = flat // self.hw, flat % self.hw
        d = torch.einsum("nij,nj->ni", self.rot[j], self.dirs[self.camera[j], p])
        d = d / d.norm(dim=-1, keepdim=True)
        return (self.origin[j].float(), d.float(), self.images[self.image_of[j], p].float(), j)

    def _antialias(self, ds: NerfDataset, n_sub: int, contrast: float, log, check_sub: int | None) -> None:
        edges = []
        for i in ds.train_idx:
            edge = contrast_edges(ds.images[i], contrast).reshape(-1)
            if ds.masks is not None:
                edge &= ds.masks[i].reshape(-1)
            edges.append(edge)
        if check_sub is not None:
            self._check_memory(ds, sum(int(e.sum()) for e in edges), check_sub)
        slots, subs, base = [], [], 0
        for edge, i in zip(edges, ds.train_idx):
            pix = np.flatnonzero(edge)
            slot = np.full(edge.size, -1, np.int64)
            slot[pix] = base + np.arange(len(pix))
            base += len(pix)
            slots.append(slot)
            subs.append(subpixel_rays(ds.cam2world[i], ds.intrinsics[i], pix, n_sub)[1].reshape(-1, n_sub, 3))
        slot = torch.from_numpy(np.concatenate(slots))
        self.sub_slot = (slot if self.kept is None else slot[self.kept.cpu()]).to(self.device)  # by drawn pixel
        self.sub_d = torch.from_numpy(np.concatenate(subs)).to(self.device)
        if log is not None:
            log(f"anti-aliasing {base} of {self.n} training pixels ({base / max(self.n, 1):.0%})")

    def _check_memory(self, ds: NerfDataset, n_edge: int, n_sub: int) -> None:
        """Refuse, before they are made, sub-pixel rays that would not fit in the memory left
        (a CPU's; the dataset's own check counts the images, not these): each anti-aliased pixel
        keeps ``n_sub`` directions (12 bytes each) and its row (8 bytes a training pixel)."""
        if self.device.type != "cpu":
            return
        need, available = n_edge * n_sub * 12 + self.n * 8, data.available_memory()
        if available is None or need <= 0.8 * available:
            return
        raise DatasetError(f"{ds.root}: anti-aliasing {n_edge} training pixels with {n_sub} sub-pixel rays each needs "
                           f"about {need / 2**30:.1f} GiB more, {available / 2**30:.1f} GiB is available; load the "
                           f"images smaller (--max-size), or train with fewer rays (--set nerf.model.antialias_rays=4) "
                           f"or none (--antialias off)")
