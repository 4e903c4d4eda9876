"""What a simulated scene is: primitives on a ground plane under a sky, with the boxes that
the simulator, the flight layer and the planner each may know about."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .primitives import Material, Primitive

__all__ = ["Scene"]


@dataclass(frozen=True)
class Scene:
    """A named, seeded scene.

    ``bounds`` (min xyz, max xyz) holds every object: the region to reconstruct.
    ``flight_volume`` is where a drone may fly (the geofence the planner and the onboard plan
    check use). ``obstacles()`` are the primitives themselves — for the simulator only; the
    planner must find obstacles in the NeRF's own density. ``look_at`` is the point a survey
    camera faces. ``sun_dir`` points toward the sun.
    """

    name: str
    seed: int
    split: str
    description: str
    primitives: tuple[Primitive, ...]
    ground: Material
    bounds: tuple[tuple[float, float, float], tuple[float, float, float]]
    flight_volume: tuple[tuple[float, float, float], tuple[float, float, float]]
    look_at: tuple[float, float, float]
    sun_dir: tuple[float, float, float] = (0.45, -0.35, 0.82)
    ambient: float = 0.35
    sky_horizon: tuple[float, float, float] = (0.78, 0.84, 0.92)
    sky_zenith: tuple[float, float, float] = (0.33, 0.52, 0.82)
    ground_extent_m: float = 60.0
    """the ground is the square within this of the origin; past its edge a ray below the horizon
    sees the horizon's colour. Seen from a few metres up that sliver of 'sky under the horizon' is
    much of what a low view gets wrong (tower_yard s1's worst held-out views after flight II: 37 %
    of their squared error). Tried at 2000 m (ground to the horizon; courtyard s0, default demo):
    the far ground became 93 % of the worst views' error and flight I's held-out 10% PSNR fell
    from 17.67 to 14.55 dB (training also slower: 881 of 1000 steps in its 150 s), so 60 m stays"""
    shadows: bool = True

    def obstacles(self) -> tuple[Primitive, ...]:
        return self.primitives

    def bounds_array(self) -> np.ndarray:
        return np.asarray(self.bounds, dtype=float)

    def flight_volume_array(self) -> np.ndarray:
        return np.asarray(self.flight_volume, dtype=float)

    def sun(self) -> np.ndarray:
        s = np.asarray(self.sun_dir, dtype=float)
        return s / np.linalg.norm(s)
