"""Photographic textures from scikit-image's bundled data (no download), plus procedural ones."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

__all__ = ["PHOTOS", "photo", "photo_mosaic"]

#: images that ship inside scikit-image (``skimage.data``), colour or grey
PHOTOS = ("astronaut", "coffee", "chelsea", "rocket", "hubble_deep_field", "immunohistochemistry",
          "retina", "brick", "grass", "gravel", "camera", "coins", "moon")


@lru_cache(maxsize=None)
def photo(name: str) -> np.ndarray:
    """A bundled photograph as float32 RGB in [0, 1], shape (H, W, 3)."""
    import skimage.data

    if name not in PHOTOS:
        raise ValueError(f"unknown photo {name!r}; choose from {PHOTOS}")
    img = getattr(skimage.data, name)()
    img = np.asarray(img, dtype=np.float32) / 255.0
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    img = img[..., :3]
    img.setflags(write=False)
    return img


def photo_mosaic(height: int, width: int, seed: int = 0) -> np.ndarray:
    """A (height, width, 3) uint8 collage of the bundled photographs at random scales."""
    from skimage.transform import resize

    rng = np.random.default_rng(seed)
    out = np.zeros((height, width, 3), np.float32)
    y = 0
    while y < height:
        tile_h = int(rng.integers(height // 4, height // 2 + 1))
        x = 0
        while x < width:
            img = photo(PHOTOS[int(rng.integers(len(PHOTOS)))])
            tile_w = int(tile_h * img.shape[1] / img.shape[0])
            tile = resize(img, (tile_h, tile_w), order=1, anti_aliasing=True)
            h, w = min(tile_h, height - y), min(tile_w, width - x)
            out[y : y + h, x : x + w] = tile[:h, :w]
            x += tile_w
        y += tile_h
    return (np.clip(out, 0, 1) * 255).astype(np.uint8)


# ----------------------------------------------------------------------------- procedural

PROCEDURAL = ("solid", "checker", "bricks", "noise", "stripes", "tiles", "planks")


def _value_noise(n: int, rng: np.random.Generator, octaves: int = 5) -> np.ndarray:
    """Tileable multi-octave value noise in [0, 1], shape (n, n)."""
    out = np.zeros((n, n), np.float32)
    amp, total = 1.0, 0.0
    for o in range(octaves):
        cells = 4 * 2**o
        grid = rng.random((cells, cells), dtype=np.float32)
        idx = np.arange(n) * cells / n
        i0 = np.floor(idx).astype(int)
        f = (idx - i0).astype(np.float32)
        f = f * f * (3 - 2 * f)
        i1 = (i0 + 1) % cells
        rows = grid[i0] * (1 - f)[:, None] + grid[i1] * f[:, None]
        out += amp * (rows[:, i0] * (1 - f)[None] + rows[:, i1] * f[None])
        total += amp
        amp *= 0.55
    return out / total


@lru_cache(maxsize=None)
def procedural(name: str, seed: int = 0, n: int = 256) -> np.ndarray:
    """A tileable procedural texture as float32 RGB in [0, 1], shape (n, n, 3)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:n, 0:n].astype(np.float32) / n
    noise = _value_noise(n, rng)
    if name == "solid":
        img = np.ones((n, n), np.float32) * 0.8
    elif name == "checker":
        img = 0.25 + 0.6 * (((xx * 8).astype(int) + (yy * 8).astype(int)) % 2)
        img = img * (0.85 + 0.3 * noise)
    elif name == "bricks":
        row = (yy * 8).astype(int)
        bx = (xx * 4 + 0.5 * (row % 2)) % 1.0
        by = (yy * 8) % 1.0
        mortar = (bx < 0.05) | (by < 0.1)
        brick_shade = rng.random((8, 5)).astype(np.float32)[row, ((xx * 4 + 0.5 * (row % 2)).astype(int)) % 5]
        img = np.where(mortar, 0.85, 0.35 + 0.3 * brick_shade) * (0.8 + 0.4 * noise)
        rgb = np.stack([img * 1.0, img * 0.55, img * 0.4], -1)
        return np.clip(rgb, 0, 1).astype(np.float32)
    elif name == "noise":
        img = noise
    elif name == "stripes":
        img = 0.3 + 0.5 * (np.sin(xx * 2 * np.pi * 6) > 0) + 0.2 * noise
    elif name == "tiles":
        t = ((xx * 6) % 1 < 0.06) | ((yy * 6) % 1 < 0.06)
        shade = rng.random((6, 6)).astype(np.float32)[(yy * 6).astype(int) % 6, (xx * 6).astype(int) % 6]
        img = np.where(t, 0.2, 0.5 + 0.4 * shade) * (0.9 + 0.2 * noise)
    elif name == "planks":
        plank = (yy * 5).astype(int)
        grain = np.sin((xx * 40 + noise * 6 + plank * 1.7) * 2 * np.pi) * 0.5 + 0.5
        img = 0.4 + 0.25 * grain + 0.15 * rng.random(5).astype(np.float32)[plank % 5]
        img = np.where((yy * 5) % 1 < 0.04, 0.15, img)
        rgb = np.stack([img, img * 0.75, img * 0.5], -1)
        return np.clip(rgb, 0, 1).astype(np.float32)
    else:
        raise ValueError(f"unknown procedural texture {name!r}; choose from {PROCEDURAL}")
    return np.clip(np.repeat(img[..., None], 3, -1), 0, 1).astype(np.float32)


def texture(name: str, seed: int = 0) -> np.ndarray:
    """``photo:NAME`` (bundled photograph) or a procedural texture name."""
    if name.startswith("photo:"):
        return photo(name.removeprefix("photo:"))
    return procedural(name, seed)


class MipTexture:
    """A texture with a box-filtered mip pyramid, sampled bilinearly with wrap-around.

    ``sample(u, v, footprint)``: u, v in texture periods (any real number), ``footprint`` the
    pixel's size in periods; the level whose texel matches the footprint is used, so distant
    surfaces fade to their average instead of aliasing.
    """

    def __init__(self, img: np.ndarray):
        levels = [np.ascontiguousarray(img, dtype=np.float32)]
        while min(levels[-1].shape[:2]) >= 8:
            a = levels[-1]
            h, w = a.shape[0] // 2 * 2, a.shape[1] // 2 * 2
            a = a[:h, :w]
            levels.append(0.25 * (a[0::2, 0::2] + a[1::2, 0::2] + a[0::2, 1::2] + a[1::2, 1::2]))
        self.levels = levels
        self.mean = img.reshape(-1, 3).mean(0)

    def sample(self, u: np.ndarray, v: np.ndarray, footprint: np.ndarray) -> np.ndarray:
        out = np.empty(u.shape + (3,), np.float32)
        texels = footprint * self.levels[0].shape[1]
        lvl = np.clip(np.floor(np.log2(np.maximum(texels, 1e-6))), 0, len(self.levels)).astype(int)
        for k in np.unique(lvl):
            m = lvl == k
            if k >= len(self.levels):
                out[m] = self.mean
                continue
            out[m] = _bilinear(self.levels[k], u[m], v[m])
        return out


def _bilinear(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    h, w = img.shape[:2]
    x = (u % 1.0) * w - 0.5
    y = (1.0 - (v % 1.0)) * h - 0.5  # v grows upward, image rows downward
    x0 = np.floor(x).astype(int)
    y0 = np.floor(y).astype(int)
    fx = (x - x0).astype(np.float32)[:, None]
    fy = (y - y0).astype(np.float32)[:, None]
    x0 %= w
    y0 %= h
    x1 = (x0 + 1) % w
    y1 = (y0 + 1) % h
    top = img[y0, x0] * (1 - fx) + img[y0, x1] * fx
    bot = img[y1, x0] * (1 - fx) + img[y1, x1] * fx
    return top * (1 - fy) + bot * fy


@lru_cache(maxsize=None)
def mip_texture(name: str, seed: int = 0) -> MipTexture:
    return MipTexture(texture(name, seed))
