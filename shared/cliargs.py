"""Argument types the command lines share."""

from __future__ import annotations

import argparse

__all__ = ["image_size", "floats", "int_range"]


def image_size(text: str) -> tuple[int, int]:
    """``WxH`` (e.g. 1920x1080) -> (width, height), each 16-8192 pixels."""
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 1920x1080, got {text!r}") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise argparse.ArgumentTypeError(f"size {w}x{h} is out of range (16-8192 per side)")
    return w, h


def floats(n: int):
    """An argparse type: ``n`` comma-separated numbers (write ``--opt=-1,2,3`` when the first
    is negative)."""

    def parse(text: str) -> tuple[float, ...]:
        try:
            v = tuple(float(x) for x in text.split(","))
        except ValueError:
            v = ()
        if len(v) != n:
            raise argparse.ArgumentTypeError(f"expected {n} comma-separated numbers, got {text!r}")
        return v

    return parse


def int_range(lo: int, hi: int):
    """An argparse type: a whole number in [lo, hi]."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{v} is out of range ({lo}-{hi})")
        return v

    return parse
