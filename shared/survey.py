"""Capture paths both sides use: the paper's rectangular survey, and poses on a sphere.

A survey pose is (position_m, yaw_deg, pitch_deg) in the world frame with the camera facing
``look_at`` (see :mod:`.geometry` for yaw/pitch). The rectangle is the scene's bounds grown by
``margin_m``, flown at one altitude, with a pose every ``spacing_m`` along its perimeter —
the paper's first flight.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .messages import CapturePose

__all__ = ["facing", "rectangle_survey", "sphere_poses", "load_poses", "save_poses"]


def load_poses(path: Path) -> list[CapturePose]:
    """Poses from JSON: ``[{"position_m": [x, y, z], "yaw_deg": .., "pitch_deg": ..}, ...]``
    or ``{"poses": [...]}``."""
    try:
        body = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: cannot read poses ({e})") from None
    items = body.get("poses") if isinstance(body, dict) else body
    if not isinstance(items, list) or not items:
        raise ValueError(f"{path}: expected a non-empty list of poses")
    return [CapturePose.from_dict(p, i) for i, p in enumerate(items)]


def save_poses(path: Path, poses: list[CapturePose]) -> Path:
    path = Path(path)
    path.write_text(json.dumps({"poses": [p.to_dict() for p in poses]}, indent=1))
    return path


def facing(position_m, look_at) -> CapturePose:
    """A capture pose at ``position_m`` whose camera looks at ``look_at``."""
    p = np.asarray(position_m, dtype=float)
    v = np.asarray(look_at, dtype=float) - p
    yaw = float(np.degrees(np.arctan2(v[0], v[1])))
    pitch = float(np.degrees(np.arctan2(v[2], np.hypot(v[0], v[1]))))
    return CapturePose(tuple(float(x) for x in p), yaw, pitch)


def rectangle_survey(bounds_min_xy, bounds_max_xy, alt_m: float, look_at, spacing_m: float = 2.0,
                     margin_m: float = 4.0, n_poses: int | None = None) -> list[CapturePose]:
    """Poses around the rectangle ``bounds`` + ``margin_m`` at ``alt_m``, every ``spacing_m``
    (or exactly ``n_poses`` evenly spaced), starting at the south-west corner, anticlockwise."""
    x0, y0 = np.asarray(bounds_min_xy, float)[:2] - margin_m
    x1, y1 = np.asarray(bounds_max_xy, float)[:2] + margin_m
    if x1 <= x0 or y1 <= y0:
        raise ValueError("survey rectangle is empty")
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]])
    seg = np.linalg.norm(np.diff(corners, axis=0), axis=1)
    perimeter = seg.sum()
    if n_poses is None:
        if spacing_m <= 0:
            raise ValueError("spacing_m must be positive")
        n_poses = max(4, int(round(perimeter / spacing_m)))
    s = np.arange(n_poses) * perimeter / n_poses
    cum = np.concatenate([[0], np.cumsum(seg)])
    poses = []
    for si in s:
        k = min(int(np.searchsorted(cum, si, side="right")) - 1, 3)
        u = (si - cum[k]) / seg[k]
        xy = corners[k] + u * (corners[k + 1] - corners[k])
        poses.append(facing([xy[0], xy[1], alt_m], look_at))
    return poses


def sphere_poses(center, radius_m: float, n: int, min_elev_deg: float = 10.0, max_elev_deg: float = 70.0,
                 look_at=None, seed: int = 0) -> list[CapturePose]:
    """``n`` poses spread evenly (a Fibonacci lattice, rotated by ``seed``) over the band of a
    sphere between two elevations, looking at ``look_at`` (default: the centre)."""
    c = np.asarray(center, dtype=float)
    look = c if look_at is None else np.asarray(look_at, dtype=float)
    rot = np.random.default_rng(seed).uniform(0, 2 * np.pi)
    z_lo, z_hi = np.sin(np.radians(min_elev_deg)), np.sin(np.radians(max_elev_deg))
    golden = np.pi * (3 - np.sqrt(5))
    out = []
    for i in range(n):
        z = z_lo + (z_hi - z_lo) * (i + 0.5) / n
        r = np.sqrt(1 - z * z)
        a = rot + golden * i
        out.append(facing(c + radius_m * np.array([r * np.cos(a), r * np.sin(a), z]), look))
    return out
