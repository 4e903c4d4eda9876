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
