"""Datasets for the NeRF engine: nerfstudio, instant-ngp and Blender formats.

Everything is turned into one :class:`NerfDataset`: float32 RGB images in [0, 1], OpenCV
camera-to-world poses in the dataset's own world frame, per-image pinhole intrinsics with
OpenCV distortion (k1 k2 p1 p2) where the format gives it, which images are held out, and the
background colour *only* when the format declares one (Blender's white). RGBA images are
composited onto that background and the alpha is then dropped: it is never used as a mask.

Formats, told apart by their files:

* **Blender**: ``transforms_{train,val,test}.json`` with ``camera_angle_x``; RGBA PNGs named
  by ``file_path`` without a suffix; held-out views are the ``test`` split.
* **nerfstudio**: ``transforms.json`` with ``fl_x fl_y cx cy w h`` globally or per frame,
  ``camera_model`` PINHOLE / OPENCV (``k1 k2 p1 p2``), optional ``applied_transform`` (kept
  for reference; poses are used as given), optional per-frame ``mask_path`` (pixels at 0 are
  not trained on; held-out views are still scored whole).
* **instant-ngp**: ``transforms.json`` with ``camera_angle_x`` (and ``_y``) or ``fl_x``,
  optional ``aabb_scale`` (a hint that the scene is unbounded).

Fisheye cameras (``is_fisheye``, ``OPENCV_FISHEYE``) and distortion beyond k1 k2 p1 p2 (``k3``
and up, FULL_OPENCV) are refused with the frame named, not silently treated as pinhole.

For nerfstudio and instant-ngp every ``holdout_every``-th frame is held out.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
from PIL import Image

from flynerf.shared import geometry
from flynerf.shared.messages import Intrinsics, shown

__all__ = ["NerfDataset", "load_dataset", "DatasetError", "available_memory", "cameras_from_transforms", "check_memory"]


class DatasetError(ValueError):
    """A dataset that cannot be read; the text says which file and what is wrong."""


#: bytes a training pixel costs in all: its float32 RGB image (12), and where masks drop pixels
#: or anti-aliasing is on an int64 index of it (8 each), with room to spare; rays are made as
#: they are drawn (:mod:`.trainrays`). 300 frames of 960x540 peaked at 2.6 GB in all
#: (docs/experiments/mission-size-capture.md). An anti-aliased capture's sub-pixel rays are
#: checked where they are made (:meth:`.trainrays.TrainingRays._check_memory`)
BYTES_PER_PIXEL = 32


def available_memory() -> int | None:
    """Bytes of memory the system can still give (Linux ``MemAvailable``), or None if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def check_memory(root, n: int, w: int, h: int, available: int | None = None) -> None:
    """Refuse, before loading, ``n`` images of ``w`` x ``h`` whose training would not fit in
    memory (with :data:`BYTES_PER_PIXEL`), naming a ``--max-size`` that would."""
    available = available_memory() if available is None else available
    need = n * w * h * BYTES_PER_PIXEL
    if available is None or need <= 0.8 * available:
        return
    fit = max(16, int(max(w, h) * math.sqrt(0.5 * available / need)))
    raise DatasetError(f"{root}: {n} images of {w}x{h} need about {need / 2**30:.1f} GiB to train on, "
                       f"{available / 2**30:.1f} GiB is available; load them smaller "
                       f"(--max-size {fit}, or --downscale)")


@dataclass
class NerfDataset:
    images: np.ndarray  #: (N, H, W, 3) float32 in [0, 1]
    cam2world: np.ndarray  #: (N, 4, 4) float64, OpenCV camera-to-world
    intrinsics: list[Intrinsics]  #: per image (after downscaling)
    train_idx: np.ndarray
    test_idx: np.ndarray
    background: np.ndarray | None  #: declared background colour (3,), or None when unknown
    fmt: str
    root: Path
    scene_box: np.ndarray | None = None  #: (2, 3) declared region of interest, if any
    unbounded_hint: bool = False
    names: list[str] = field(default_factory=list)
    meta: dict = field(default_factory=dict)
    load_args: dict = field(default_factory=dict)  #: how load_dataset was called (to load it again)
    masks: np.ndarray | None = None
    """(N, H, W) bool, True where a pixel may be trained on (nerfstudio ``mask_path``: 0 in the
    mask = ignore, e.g. the operator's shadow or a passer-by); None when no frame has a mask"""

    @property
    def hw(self) -> tuple[int, int]:
        return self.images.shape[1], self.images.shape[2]

    def subset(self, idx) -> "NerfDataset":
        idx = np.asarray(idx)
        return NerfDataset(self.images[idx], self.cam2world[idx], [self.intrinsics[i] for i in idx],
                           np.arange(len(idx)), np.arange(0), self.background, self.fmt, self.root,
                           self.scene_box, self.unbounded_hint, [self.names[i] for i in idx], self.meta,
                           self.load_args, None if self.masks is None else self.masks[idx])


class _Frame(NamedTuple):
    """One frame, checked, before its image is loaded."""

    image: Path
    image_wh: tuple[int, int]  #: on disk
    size: tuple[int, int]  #: as loaded
    intrinsics: Intrinsics  #: at ``size``
    cam2world: np.ndarray
    split: str
    name: str
    mask: Path | None
    where: str


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise DatasetError(f"cannot read {path}: {e}") from None


def _inside(root: Path, file_path, where: str, what: str) -> Path:
    """``root / file_path``, refused when ``file_path`` is not a relative path inside ``root``."""
    if not isinstance(file_path, str) or not file_path:
        raise DatasetError(f"{where}: {what} must be a path, got {shown(file_path)}")
    p = root / file_path
    if Path(file_path).is_absolute() or not p.resolve().is_relative_to(root.resolve()):
        raise DatasetError(f"{where}: {what} {shown(file_path)} leads outside the dataset folder {root}")
    return p


def _resolve_image(root: Path, file_path, where: str, what: str = "file_path") -> Path:
    """``file_path`` under ``root`` (an extension may be left off); one that is absolute or
    leads out of the dataset folder is refused, as a path a dataset from elsewhere must not name."""
    p = _inside(root, file_path, where, what)
    if p.is_file():
        return p
    for suffix in (".png", ".jpg", ".jpeg", ".PNG", ".JPG"):
        q = p.with_name(p.name + suffix)
        if q.is_file():
            return q
    raise DatasetError(f"{where}: image {p} does not exist")


def _image_size(path: Path, where: str) -> tuple[int, int]:
    try:
        with Image.open(path) as im:
            return im.size
    except (OSError, Image.DecompressionBombError) as e:
        raise DatasetError(f"{where}: cannot read image {path}: {e}") from None


def _load_image(path: Path, size: tuple[int, int] | None, background: np.ndarray | None,
                where: str = "") -> np.ndarray:
    try:
        with Image.open(path) as im:
            has_alpha = im.mode in ("RGBA", "LA") or (im.mode == "P" and "transparency" in im.info)
            im = im.convert("RGBA" if has_alpha else "RGB")
            if size is not None and im.size != size:
                im = im.resize(size, Image.Resampling.BOX if size[0] < im.size[0] else Image.Resampling.BICUBIC)
            a = np.asarray(im, dtype=np.float32) / 255.0
    except (OSError, Image.DecompressionBombError) as e:  # truncated, not an image
        raise DatasetError(f"{where or path}: cannot read image {path}: {e}") from None
    if a.shape[-1] == 4:
        bg = background if background is not None else np.zeros(3, np.float32)
        a = a[..., :3] * a[..., 3:] + bg * (1 - a[..., 3:])  # composite, then forget alpha
    return a


def _load_mask(path: Path, image_wh: tuple[int, int], size: tuple[int, int], where: str) -> np.ndarray:
    """A nerfstudio mask (single channel, the image's size; 0 = ignore) as bool (H, W) at ``size``."""
    try:
        with Image.open(path) as im:
            if im.size != image_wh:
                raise DatasetError(f"{where}: mask {path} is {im.size[0]}x{im.size[1]}, "
                                   f"its image {image_wh[0]}x{image_wh[1]}")
            m = im.convert("L")
            if m.size != size:
                m = m.resize(size, Image.Resampling.NEAREST)
            return np.asarray(m) > 127
    except OSError as e:
        raise DatasetError(f"{where}: cannot read mask {path}: {e}") from None


def _number(m: dict, key: str, where: str, default=None, positive: bool = False, whole: bool = False) -> float:
    """Field ``key`` of a transforms file as a finite number (``default`` where it is absent)."""
    v = m.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
            or (positive and v <= 0) or (whole and v != int(v)):
        kind = "a whole number > 0" if whole else "a number > 0" if positive else "a finite number"
        raise DatasetError(f"{where}: {key!r} must be {kind}, got {shown(v)}")
    return int(v) if whole else float(v)


def _intrinsics(d: dict, top: dict, img_wh: tuple[int, int] | None, where: str) -> Intrinsics:
    m = {**top, **d}
    if img_wh is None and ("w" not in m or "h" not in m):
        raise DatasetError(f"{where}: image size unknown (no w/h)")
    w = _number(m, "w", where, img_wh[0] if img_wh else None, positive=True, whole=True)
    h = _number(m, "h", where, img_wh[1] if img_wh else None, positive=True, whole=True)
    if "fl_x" in m:
        fx = _number(m, "fl_x", where, positive=True)
        fy = _number(m, "fl_y", where, fx, positive=True)
    elif "camera_angle_x" in m:
        ax = _number(m, "camera_angle_x", where, positive=True)
        fx = 0.5 * w / math.tan(0.5 * ax)
        fy = 0.5 * h / math.tan(0.5 * _number(m, "camera_angle_y", where, positive=True)) if "camera_angle_y" in m else fx
        if not (math.isfinite(fx) and fx > 0 and math.isfinite(fy) and fy > 0):
            raise DatasetError(f"{where}: camera_angle_x / camera_angle_y must be angles in (0, pi) radians")
    else:
        raise DatasetError(f"{where}: no focal length (fl_x or camera_angle_x)")
    cx = _number(m, "cx", where, w / 2)
    cy = _number(m, "cy", where, h / 2)
    model = str(m.get("camera_model", "OPENCV"))
    if model not in ("PINHOLE", "SIMPLE_PINHOLE", "OPENCV", "SIMPLE_RADIAL", "RADIAL"):
        raise DatasetError(f"{where}: camera_model {model!r} is not supported (pinhole / OPENCV only)")
    if m.get("is_fisheye"):
        raise DatasetError(f"{where}: fisheye cameras (is_fisheye) are not supported (pinhole / OPENCV only)")
    extra = [k for k in ("k3", "k4", "k5", "k6") if _number(m, k, where, 0.0) != 0.0]
    if extra:
        raise DatasetError(f"{where}: distortion terms {', '.join(extra)} are not supported "
                           f"(OPENCV k1 k2 p1 p2 only; undistort the images first)")
    dist = tuple(_number(m, k, where, 0.0) for k in ("k1", "k2", "p1", "p2"))
    return Intrinsics(w, h, fx, fy, cx, cy, dist if any(dist) else None)


def _pose(f: dict, where: str) -> np.ndarray:
    t = np.asarray(f.get("transform_matrix"), dtype=np.float64)
    if t.shape == (3, 4):
        t = np.vstack([t, [0, 0, 0, 1]])
    if t.shape != (4, 4) or not np.all(np.isfinite(t)):
        raise DatasetError(f"{where}: transform_matrix must be a finite 4x4 matrix")
    return geometry.opencv_from_opengl_c2w(t)


def cameras_from_transforms(path: Path, size: tuple[int, int] | None = None) -> list[tuple[np.ndarray, Intrinsics]]:
    """The cameras of a transforms file (nerfstudio or Blender format), to render at: each
    frame's pose and intrinsics. A frame without ``w``/``h`` (Blender's files have none) takes
    its image's size when the image is beside the file, else ``size``."""
    path = Path(path)
    body = _read_json(path)
    if not isinstance(body, dict) or not isinstance(body.get("frames"), list) or not body["frames"]:
        raise DatasetError(f"{path}: no frames (a transforms file has a non-empty 'frames' list)")
    cams = []
    for i, f in enumerate(body["frames"]):
        where = f"{path} frames[{i}]"
        if not isinstance(f, dict):
            raise DatasetError(f"{where}: a frame must be an object, got {shown(f)}")
        wh = None
        if "w" not in {**body, **f} or "h" not in {**body, **f}:
            try:
                wh = _image_size(_resolve_image(path.parent, f.get("file_path"), where), where)
            except DatasetError:
                if size is None:
                    raise DatasetError(f"{where}: no w/h and no image to take the size from: "
                                       "give the size to render at (--size WxH)") from None
                wh = tuple(size)
        cams.append((_pose(f, where), _intrinsics(f, body, wh, where)))
    return cams


def _target_size(w: int, h: int, downscale: float, max_size: int | None) -> tuple[int, int]:
    s = 1.0 / downscale
    if max_size is not None and max(w, h) * s > max_size:
        s = max_size / max(w, h)
    return max(1, round(w * s)), max(1, round(h * s))


def load_dataset(path: str | Path, downscale: float = 1.0, max_size: int | None = None,
                 holdout_every: int = 8, background: tuple[float, float, float] | None = None,
                 max_test: int | None = None) -> NerfDataset:
    """Read a dataset folder (or its transforms file) in any of the three formats."""
    root = Path(path)
    if root.is_file():
        root = root.parent
    if not root.is_dir():
        raise DatasetError(f"dataset {root} does not exist")
    if (root / "transforms_train.json").is_file():
        fmt = "blender"
        splits = {s: _read_json(root / f"transforms_{s}.json") for s in ("train", "test")
                  if (root / f"transforms_{s}.json").is_file()}
        items = [(s, f, body) for s, body in splits.items() for f in body.get("frames", [])]
        bg = np.asarray(background if background is not None else (1.0, 1.0, 1.0), np.float32)
        top = {}
    elif (root / "transforms.json").is_file():
        body = _read_json(root / "transforms.json")
        fmt = "nerfstudio" if ("fl_x" in body or "fl_x" in (body.get("frames") or [{}])[0]) and "aabb_scale" not in body else "instant-ngp"
        frames = body.get("frames")
        if not isinstance(frames, list) or not frames:
            raise DatasetError(f"{root / 'transforms.json'}: 'frames' must be a non-empty list")
        items = [("all", f, body) for f in frames]
        bg = None if background is None else np.asarray(background, np.float32)
        top = body
    else:
        raise DatasetError(f"{root} holds no transforms.json nor transforms_train.json")
    checked: list[_Frame] = []  # every frame checked (and its image's size read) before any image is loaded
    for i, (s, f, body) in enumerate(items):
        where = f"{root / (f'transforms_{s}.json' if fmt == 'blender' else 'transforms.json')} frames[{i}]"
        if not isinstance(f, dict) or "file_path" not in f:
            raise DatasetError(f"{where}: a frame must be an object with a file_path")
        img_path = _resolve_image(root, f["file_path"], where)
        wh = _image_size(img_path, where)
        k = _intrinsics(f, {k: v for k, v in body.items() if k != "frames"}, wh, where)
        if (k.width, k.height) != wh:
            k = Intrinsics(wh[0], wh[1], k.fx * wh[0] / k.width, k.fy * wh[1] / k.height,
                           k.cx * wh[0] / k.width, k.cy * wh[1] / k.height, k.distortion)
        size = _target_size(wh[0], wh[1], downscale, max_size)
        mask = None
        if f.get("mask_path"):
            mask = _inside(root, f["mask_path"], where, "mask_path")
            if not mask.is_file():
                raise DatasetError(f"{where}: mask {mask} does not exist")
        checked.append(_Frame(img_path, wh, size, k if size == wh else k.scaled(size[0] / wh[0]), _pose(f, where), s,
                              str(f["file_path"]), mask, where))
    sizes = sorted({fr.size for fr in checked})
    if len(sizes) != 1:
        raise DatasetError(f"{root}: images of different sizes {sizes} are not supported")
    check_memory(root, len(checked), *sizes[0])
    w, h = sizes[0]
    images = np.empty((len(checked), h, w, 3), np.float32)  # filled in place: no second copy of the capture
    for i, fr in enumerate(checked):
        images[i] = _load_image(fr.image, fr.size, bg, fr.where)
    masks = None
    if any(fr.mask is not None for fr in checked):
        masks = np.stack([np.ones(fr.size[::-1], bool) if fr.mask is None
                          else _load_mask(fr.mask, fr.image_wh, fr.size, fr.where) for fr in checked])
    intr, names = [fr.intrinsics for fr in checked], [fr.name for fr in checked]
    split = np.asarray([fr.split for fr in checked])
    if fmt == "blender":
        train_idx = np.nonzero(split == "train")[0]
        test_idx = np.nonzero(split == "test")[0]
    else:
        n = len(images)
        test_mask = np.zeros(n, bool)
        if holdout_every > 0:
            test_mask[::holdout_every] = True
        train_idx, test_idx = np.nonzero(~test_mask)[0], np.nonzero(test_mask)[0]
    if max_test is not None and len(test_idx) > max_test:
        test_idx = test_idx[np.linspace(0, len(test_idx) - 1, max_test).round().astype(int)]
    box = top.get("scene_bounds") or top.get("aabb")
    scene_box = np.asarray(box, dtype=np.float64) if box is not None else None
    if scene_box is not None and scene_box.shape != (2, 3):
        raise DatasetError(f"{root}: scene_bounds / aabb must be [[xmin, ymin, zmin], [xmax, ymax, zmax]]")
    load_args = {"downscale": downscale, "max_size": max_size, "holdout_every": holdout_every,
                 "background": None if background is None else list(background), "max_test": max_test}
    poses = np.stack([fr.cam2world for fr in checked])
    return NerfDataset(images, poses, intr, train_idx, test_idx, bg, fmt, root,
                       scene_box, bool(top.get("aabb_scale", 1) > 1) if fmt == "instant-ngp" else False, names,
                       {"applied_transform": top.get("applied_transform")}, load_args, masks)
