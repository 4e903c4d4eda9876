"""Evidence the NeRF cannot fake: a render checked against what the training cameras saw.

Every pixel of a candidate's render lands on a surface point at its rendered depth. The
training (*reference*) views that see that point — inside their frame, not hidden by their own
rendered depth, not from much farther away: the tests of
:class:`~flynerf.ground.planner.coverage.ViewCoverage` — recorded its real colour. Per pixel:

* ``err``: the mean absolute difference (over RGB, in [0, 1]) between the render and those
  views' colours, each reference's exposure first matched to the render over the pixels they
  share (an image's exposure is not the NeRF's error);
* ``spread``: how much those views disagree with each other (RGB standard deviation): large
  where the rendered depth is wrong, whatever colour the NeRF drew there;
* ``seen``: how many of them see it (0: no camera saw it, so nothing there is known);
* ``acc``: the NeRF's opacity along the ray.

:func:`nearest_camera` gives the plainest signal of all, how far the candidate is from the
nearest training camera and how differently it looks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flynerf.ground.nerf.rays import image_rays
from flynerf.ground.planner.coverage import CoverageConfig, ViewCoverage
from flynerf.shared.messages import Intrinsics

__all__ = ["EvidenceConfig", "Evidence", "ReferenceViews", "nearest_camera", "evidence_signals", "CHANNELS", "MODEL_INPUTS", "model_input"]

#: the evidence maps' channels, in the order :meth:`Evidence.stack` and the files hold them
CHANNELS = ("err", "spread", "seen", "acc")
#: an evidence model's inputs (``Preprocess.inputs``): the render, then the maps
MODEL_INPUTS = ("rgb",) + CHANNELS
#: where each map saturates in the model's input: errors and spreads of a quarter of the range
#: are as bad as it gets, and four references seeing a pixel are as good
_FULL = np.array([0.25 * 255, 0.25 * 255, 4, 255], np.float32)


def model_input(rgb, stacks) -> np.ndarray:
    """An evidence model's input (N, H, W, 7) float32 in [0, 1]: the renders (N, H, W, 3) uint8
    beside their evidence as :meth:`Evidence.stack` writes it (N, H, W, 4) uint8."""
    rgb, stacks = np.asarray(rgb), np.asarray(stacks)
    if rgb.dtype != np.uint8 or stacks.dtype != np.uint8:
        raise ValueError(f"model_input takes uint8 renders and evidence stacks, got {rgb.dtype} and {stacks.dtype}")
    if rgb.shape[:-1] != stacks.shape[:-1] or rgb.shape[-1] != 3 or stacks.shape[-1] != len(CHANNELS):
        raise ValueError(f"renders {rgb.shape} and evidence {stacks.shape} must be (N, H, W, 3) and (N, H, W, 4) alike")
    ev = np.minimum(stacks.astype(np.float32) / _FULL, 1.0)
    return np.concatenate([rgb.astype(np.float32) / 255, ev], -1)


@dataclass(frozen=True)
class EvidenceConfig:
    coverage: CoverageConfig = CoverageConfig(max_distance_ratio=4.0)
    """which references see a point; farther ones than the planner's coverage counts, as a
    coarser view of a point still says what colour it is"""
    match_exposure: bool = True
    """scale each reference's colours (per channel, by the median ratio, within [0.5, 2]) to the
    render's over the pixels it sees before comparing: the median, so that a wrongly drawn
    part of the render (less than half of what the reference shares) does not set the scale"""
    min_shared_px: int = 32  #: fewer shared pixels than this: that reference's exposure is left as it is


@dataclass
class Evidence:
    """One candidate's evidence maps, (H, W) each."""

    err: np.ndarray
    spread: np.ndarray
    seen: np.ndarray  #: int, number of references that see the pixel
    acc: np.ndarray
    min_views: int = 2

    def summary(self) -> dict:
        """Scalars of the maps: ``coverage`` (the share of pixels at least ``min_views``
        references saw), ``err`` and ``spread`` (means over the pixels any reference saw; 1
        when none did) and ``unseen`` (the share no reference saw)."""
        any_ = self.seen > 0
        mean = lambda m: float(m[any_].mean()) if any_.any() else 1.0  # noqa: E731
        return {"coverage": float(np.mean(self.seen >= self.min_views)), "err": mean(self.err),
                "spread": mean(self.spread), "unseen": float(np.mean(~any_))}

    def stack(self, max_seen: int = 255) -> np.ndarray:
        """(H, W, 4) uint8 in :data:`CHANNELS` order (err, spread, acc scaled by 255, clipped;
        seen as a count, up to ``max_seen``): what the dataset writes as an RGBA PNG."""
        q = lambda m: (np.clip(m, 0, 1) * 255 + 0.5).astype(np.uint8)  # noqa: E731
        return np.stack([q(self.err), q(self.spread), np.minimum(self.seen, max_seen).astype(np.uint8), q(self.acc)], -1)


def nearest_camera(cam2world: np.ndarray, cams) -> tuple[float, float]:
    """(metres to the nearest training camera's centre, degrees between its optical axis and
    the candidate's)."""
    c2w = np.asarray(cam2world, float)
    cs = np.asarray(cams, float).reshape(-1, 4, 4)
    d = np.linalg.norm(cs[:, :3, 3] - c2w[:3, 3], axis=1)
    i = int(np.argmin(d))
    cos = float(np.clip(cs[i, :3, 2] @ c2w[:3, 2], -1.0, 1.0))
    return float(d[i]), float(np.degrees(np.arccos(cos)))


def evidence_signals(ev: Evidence, cam2world: np.ndarray, cams) -> dict:
    """A render's scalar signals: its evidence summary and its nearest training camera (of ``cams``)."""
    dist, angle = nearest_camera(cam2world, cams)
    return {**ev.summary(), "nearest_m": dist, "nearest_deg": angle}


def _bilinear(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``img`` (H, W, 3) at pixel coordinates (u, v) whose pixel centres lie at +0.5."""
    h, w = img.shape[:2]
    x = np.clip(u - 0.5, 0, w - 1)
    y = np.clip(v - 0.5, 0, h - 1)
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    top = img[y0, x0] * (1 - fx) + img[y0, x1] * fx
    bottom = img[y1, x0] * (1 - fx) + img[y1, x1] * fx
    return top * (1 - fy) + bottom * fy


class ReferenceViews:
    """The training views as references: their coverage (poses, intrinsics, rendered depth) and
    their images at the depth maps' sizes."""

    def __init__(self, coverage: ViewCoverage, images, cfg: EvidenceConfig = EvidenceConfig()):
        if len(images) != len(coverage.cams):
            raise ValueError(f"need one image per reference view: {len(images)} images, {len(coverage.cams)} views")
        self.images = []
        for i, (im, k) in enumerate(zip(images, coverage.intrinsics)):
            im = np.asarray(im, np.float32)
            if im.shape != (k.height, k.width, 3):
                raise ValueError(f"reference {i}: image of shape {im.shape}, its camera is {k.width}x{k.height}")
            self.images.append(im)
        self.coverage = coverage
        self.cfg = cfg
        self._packed = None

    @classmethod
    def from_model(cls, model, cam2worlds, intrinsics: list[Intrinsics], images, cfg: EvidenceConfig = EvidenceConfig()):
        """Render each training view's depth with ``model`` (at most ``cfg.coverage.max_width``
        wide) and resize its image to match (Pillow's area filter)."""
        return cls.from_coverage(ViewCoverage.from_model(model, cam2worlds, intrinsics, cfg.coverage), images, cfg)

    @classmethod
    def from_coverage(cls, coverage: ViewCoverage, images, cfg: EvidenceConfig = EvidenceConfig()):
        """The references of a coverage already made (its depth maps reused, its tests replaced
        by ``cfg.coverage``), their full-size ``images`` resized to its depth maps."""
        from PIL import Image

        small = []
        for im, k in zip(images, coverage.intrinsics):
            im = np.asarray(im, np.float32)
            if im.shape[:2] != (k.height, k.width):
                u8 = (np.clip(im, 0, 1) * 255 + 0.5).astype(np.uint8)
                im = np.asarray(Image.fromarray(u8).resize((k.width, k.height), Image.Resampling.BOX), np.float32) / 255
            small.append(im)
        return cls(ViewCoverage(coverage.cams, coverage.intrinsics, coverage.depths, cfg.coverage), small, cfg)

    def evidence(self, cam2world: np.ndarray, intr: Intrinsics, rgb: np.ndarray, depth: np.ndarray,
                 acc: np.ndarray) -> Evidence:
        """The evidence maps of a candidate's render (its ``rgb`` (H, W, 3), ``depth`` and
        ``acc`` (H, W), as :func:`~flynerf.ground.nerf.render.render_view` gives them): every
        reference in one compiled pass (:meth:`evidence_reference` is the same in NumPy)."""
        from flynerf.ground.planner._visibility import accumulate_references

        c2w, rgb, depth, points = self._candidate(cam2world, intr, rgb, depth)
        sums = _sums(len(points))
        seen, u, v = self.coverage.visible_arrays(points, depth, origin=c2w[:3, 3])
        accumulate_references(seen, u, v, self._packed_images(), self.coverage.packed().size, rgb.astype(np.float64),
                              self.cfg.match_exposure, self.cfg.min_shared_px, *sums)
        return self._maps(intr, acc, *sums)

    def evidence_reference(self, cam2world: np.ndarray, intr: Intrinsics, rgb: np.ndarray, depth: np.ndarray,
                           acc: np.ndarray) -> Evidence:
        """:meth:`evidence`, one reference at a time in NumPy."""
        c2w, rgb, depth, points = self._candidate(cam2world, intr, rgb, depth)
        n, err, s1, s2 = sums = _sums(len(points))
        for i, seen, u, v in self.coverage.visible_reference(points, depth, origin=c2w[:3, 3]):
            if not seen.any():
                continue
            col = _bilinear(self.images[i], u[seen], v[seen])
            if self.cfg.match_exposure and len(col) >= self.cfg.min_shared_px:
                mine = rgb[seen]
                ok = col > 0.02
                ratio = np.where(ok, mine / np.maximum(col, 0.02), np.nan)
                gain = np.nan_to_num(np.nanmedian(ratio, 0), nan=1.0) if ok.any(0).all() else np.ones(3)
                col = col * np.clip(gain, 0.5, 2.0)
            n[seen] += 1
            err[seen] += np.abs(col - rgb[seen]).mean(1)
            s1[seen] += col
            s2[seen] += col * col
        return self._maps(intr, acc, *sums)

    def _candidate(self, cam2world, intr: Intrinsics, rgb, depth):
        h, w = intr.height, intr.width
        rgb = np.asarray(rgb, np.float32).reshape(-1, 3)
        depth = np.asarray(depth, float).reshape(-1)
        if len(rgb) != h * w or depth.size != h * w:
            raise ValueError(f"a {w}x{h} camera needs {h * w} pixels of colour and depth, got {len(rgb)} and {depth.size}")
        c2w = np.asarray(cam2world, float)
        o, d = image_rays(c2w, intr)
        return c2w, rgb, depth, o.astype(float) + d.astype(float) * depth[:, None]

    def _packed_images(self) -> np.ndarray:
        """The references' images in one (V, H, W, 3) array, padded to the largest."""
        if self._packed is None:
            hmax = max((im.shape[0] for im in self.images), default=1)
            wmax = max((im.shape[1] for im in self.images), default=1)
            self._packed = np.zeros((len(self.images), hmax, wmax, 3), np.float32)
            for i, im in enumerate(self.images):
                self._packed[i, : im.shape[0], : im.shape[1]] = im
        return self._packed

    def _maps(self, intr: Intrinsics, acc, n, err, s1, s2) -> Evidence:
        h, w = intr.height, intr.width
        k = np.maximum(n, 1)[:, None]
        spread = np.sqrt(np.maximum(s2 / k - (s1 / k) ** 2, 0.0)).mean(1)
        return Evidence((err / k[:, 0]).reshape(h, w), spread.reshape(h, w), n.reshape(h, w),
                        np.asarray(acc, float).reshape(h, w), self.coverage.cfg.min_views)


def _sums(n: int):
    """Per-pixel count of references, absolute error and colour sums: zeros to add into."""
    return np.zeros(n, np.int32), np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3))
