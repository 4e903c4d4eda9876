"""Argument types the command lines share."""

from __future__ import annotations

import argparse

__all__ = ["image_size"]


def image_size(text: str) -> tuple[int, int]:
    """``WxH`` (e.g. 1920x1080) -> (width, height), each 16-8192 pixels."""
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 1920x1080, got {text!r}") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise argparse.ArgumentTypeError(f"size {w}x{h} is out of range (16-8192 per side)")
    return w, h
