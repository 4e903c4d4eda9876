"""Image codecs: JPEG for colour (simplejpeg / libjpeg-turbo), 16-bit PNG for depth (Pillow)."""

from __future__ import annotations

import io

import numpy as np

# simplejpeg and Pillow (the onboard and ground extras) are imported by the codecs that use them:
# shared/ itself needs only numpy and msgpack.

__all__ = ["encode_jpeg", "decode_jpeg", "jpeg_size", "encode_depth_png", "decode_depth_png"]


def encode_jpeg(rgb: np.ndarray, quality: int = 90) -> bytes:
    """Encode an (H, W, 3) uint8 RGB image as JPEG."""
    import simplejpeg

    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"expected an (H, W, 3) uint8 image, got {rgb.shape} {rgb.dtype}")
    if not 1 <= quality <= 100:
        raise ValueError(f"JPEG quality must be 1-100, got {quality}")
    return simplejpeg.encode_jpeg(np.ascontiguousarray(rgb), quality=quality, colorspace="RGB")


def decode_jpeg(data: bytes) -> np.ndarray:
    """Decode JPEG bytes to an (H, W, 3) uint8 RGB image."""
    import simplejpeg

    try:
        return simplejpeg.decode_jpeg(data, colorspace="RGB")
    except ValueError as e:
        raise ValueError(f"corrupt JPEG: {e}") from None


def jpeg_size(data: bytes) -> tuple[int, int]:
    """(width, height) from a JPEG header without decoding the pixels."""
    import simplejpeg

    try:
        h, w, _, _ = simplejpeg.decode_jpeg_header(data)
    except ValueError as e:
        raise ValueError(f"corrupt JPEG header: {e}") from None
    return int(w), int(h)


def encode_depth_png(depth_m: np.ndarray, scale_m: float = 0.001) -> bytes:
    """Encode metric depth (H, W) as a 16-bit PNG in units of ``scale_m`` (0 = no depth)."""
    from PIL import Image

    depth_m = np.asarray(depth_m, dtype=np.float64)
    if depth_m.ndim != 2:
        raise ValueError(f"depth must be (H, W), got {depth_m.shape}")
    units = np.where(np.isfinite(depth_m), np.round(depth_m / scale_m), 0)
    units = np.clip(units, 0, 65535).astype(np.uint16)
    buf = io.BytesIO()
    Image.fromarray(units).save(buf, format="PNG")
    return buf.getvalue()


def decode_depth_png(data: bytes, scale_m: float = 0.001) -> np.ndarray:
    """Decode a 16-bit depth PNG to metres (float32, 0 where there was no depth)."""
    from PIL import Image

    try:
        img = Image.open(io.BytesIO(data))
        units = np.asarray(img)
    except Exception as e:
        raise ValueError(f"corrupt depth PNG: {e}") from None
    if units.ndim != 2:
        raise ValueError(f"depth PNG must be single-channel, got shape {units.shape}")
    return units.astype(np.float32) * np.float32(scale_m)
