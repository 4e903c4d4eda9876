"""What a flight costs of the battery, one model for the vehicle, the station and the drone.

A battery lasts ``full_s`` seconds of hover; each metre flown costs as much as ``s_per_m``
seconds of hover on top (moving draws more than holding still). ``reserve_pct`` is kept for
returning and landing and is never planned: a plan fits when its cost is at most the charge
left above the reserve. The simulated vehicle drains its battery by this model, the station's
planner drops poses until the route fits, and the drone refuses a plan that does not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["EnergyModel", "plan_cost"]


@dataclass(frozen=True)
class EnergyModel:
    full_s: float = 1200.0  #: hover time on a full battery, s
    s_per_m: float = 0.2  #: each metre flown costs this many seconds of hover on top
    reserve_pct: float = 25.0  #: kept to return and land, never planned

    def __post_init__(self):
        if not (math.isfinite(self.full_s) and self.full_s > 0):
            raise ValueError(f"full_s must be a flight time > 0 s, got {self.full_s!r}")
        if not (math.isfinite(self.s_per_m) and self.s_per_m >= 0):
            raise ValueError(f"s_per_m must be >= 0, got {self.s_per_m!r}")
        if not (0 <= self.reserve_pct < 100):
            raise ValueError(f"reserve_pct must lie in [0, 100), got {self.reserve_pct!r}")

    def pct(self, flight_s: float, path_m: float) -> float:
        """The battery a flight of ``flight_s`` seconds over ``path_m`` metres uses, in percent."""
        return 100.0 * (flight_s + self.s_per_m * path_m) / self.full_s

    def available_pct(self, battery_pct: float) -> float:
        """What may be planned from a battery at ``battery_pct``: the charge above the reserve."""
        return max(0.0, float(battery_pct) - self.reserve_pct)


def plan_cost(start, positions, captures: int, speed_mps: float, dwell_s: float = 2.0,
              climb_mps: float = 2.0, airborne: bool = False) -> tuple[float, float]:
    """(path m, flight s) of flying straight from ``start`` through ``positions`` at ``speed_mps``,
    dwelling ``dwell_s`` at each of ``captures`` captures; from the ground (``airborne`` False)
    the climb to the first position and the descent from it count too."""
    pts = [np.asarray(start, float)] + [np.asarray(p, float) for p in positions]
    path = float(sum(np.linalg.norm(pts[k + 1] - pts[k]) for k in range(len(pts) - 1)))
    climb = 0.0 if airborne or len(pts) < 2 else 2 * max(0.0, float(pts[1][2]))
    return path, path / speed_mps + dwell_s * captures + climb / climb_mps
