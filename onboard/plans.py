"""What the drone checks before it flies a capture plan, in order, each refusal with a reason.

1. **Origin**: the plan's station is the configured ground station and, when its public keys
   are trusted, one of them verifies its signature (Ed25519, :mod:`flynerf.shared.signing`).
2. **Freshness and order**: issued no more than ``max_age_s`` ago (and not in the future
   beyond ``max_clock_skew_s``), with a ``plan_seq`` above the last accepted one — the last
   accepted seq is kept on disk, so a restart does not reopen replays.
3. **Safety**: pose count, speed, every pose inside the geofence and above the minimum
   altitude, outside every keep-out box by ``clearance_m``, and no leg crossing a keep-out box.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flynerf.shared.files import atomic_write
from flynerf.shared.energy import EnergyModel, plan_cost
from flynerf.shared.messages import CapturePlan, shown
from flynerf.shared.signing import verify_plan

__all__ = ["PlanPolicy", "PlanGate"]


@dataclass(frozen=True)
class PlanPolicy:
    station_id: str = "ground1"
    trusted: tuple[bytes, ...] = ()
    """the station's Ed25519 public keys (32 bytes each; more than one while a key is rotated);
    none: unsigned plans are taken (the agent starts so only when told it is insecure)"""
    max_age_s: float = 120.0
    max_clock_skew_s: float = 5.0
    max_poses: int = 200
    max_speed_mps: float = 5.0
    geofence_lo: tuple[float, float, float] = (-50.0, -50.0, 1.0)  #: world ENU
    geofence_hi: tuple[float, float, float] = (50.0, 50.0, 40.0)
    min_alt_m: float = 1.0
    keep_out: tuple = ()  #: ((lo xyz), (hi xyz)) boxes the drone must never enter
    clearance_m: float = 0.5
    energy: EnergyModel | None = EnergyModel()
    """what a plan costs of the battery; a plan must fit in the charge above the reserve (None: not checked)"""

    def __post_init__(self):
        for k, (lo, hi) in enumerate(self.keep_out):
            if len(lo) != 3 or len(hi) != 3 or any(a >= b for a, b in zip(lo, hi)):
                raise ValueError(f"keep-out box {k} ({', '.join(f'{x:g}' for x in (*lo, *hi))}): each low corner "
                                 f"coordinate must be below the high one")


def _seg_hits_box(a, b, lo, hi) -> bool:
    """Whether segment a-b meets the box [lo, hi] (slab test)."""
    d = b - a
    t0, t1 = 0.0, 1.0
    for i in range(3):
        if abs(d[i]) < 1e-12:
            if a[i] < lo[i] or a[i] > hi[i]:
                return False
            continue
        u, v = (lo[i] - a[i]) / d[i], (hi[i] - a[i]) / d[i]
        t0, t1 = max(t0, min(u, v)), min(t1, max(u, v))
        if t0 > t1:
            return False
    return True


@dataclass
class PlanGate:
    """Checks plans against a policy and remembers the last accepted seq in ``state_path``."""

    policy: PlanPolicy
    state_path: Path | None = None
    last_seq: int = -1
    refused: dict = field(default_factory=dict)
    last_refusal_authentic: bool = False
    """whether the plan last checked passed the origin checks (its station's, signed, fresh, new):
    a refusal then is of the station's own plan, not of a forgery or a replay"""

    def __post_init__(self):
        if self.state_path is not None and Path(self.state_path).is_file():
            self.last_seq = int(json.loads(Path(self.state_path).read_text()).get("last_plan_seq", -1))

    def check(self, plan: CapturePlan, start_m=None, now_s: float | None = None, battery_pct: float | None = None,
              airborne: bool = False) -> str:
        """'' when the plan may be flown, else the reason it may not (``battery_pct``: the
        vehicle's charge now, None: the battery is not checked; ``airborne``: it hovers, no
        take-off to pay for)."""
        origin = self._origin(plan, time.time() if now_s is None else now_s)
        self.last_refusal_authentic = not origin
        reason = origin or self._content(plan, start_m)
        if not reason and battery_pct is not None and self.policy.energy is not None and start_m is not None:
            reason = self._battery(plan, start_m, battery_pct, airborne)
        if reason:
            key = reason.split(":")[0]
            self.refused[key] = self.refused.get(key, 0) + 1
        return reason

    def accept(self, plan: CapturePlan) -> None:
        self.last_seq = plan.plan_seq
        if self.state_path is not None:
            atomic_write(self.state_path, json.dumps({"last_plan_seq": self.last_seq}))

    def _battery(self, plan: CapturePlan, start_m, battery_pct: float, airborne: bool) -> str:
        e, pol = self.policy.energy, self.policy
        start = np.asarray(start_m, float).copy()
        start[2] = max(start[2], pol.min_alt_m)  # from the ground it takes off straight up, as the station plans
        path, flight_s = plan_cost(start, [p.position_m for p in plan.poses], sum(p.capture for p in plan.poses),
                                   plan.speed_mps, airborne=airborne)
        need, have = e.pct(flight_s, path), e.available_pct(battery_pct)
        if need > have:
            return (f"over the battery: the plan needs {need:.0f}% ({path:.0f} m, {flight_s:.0f} s), "
                    f"{battery_pct:.0f}% left with {e.reserve_pct:g}% kept to return and land")
        return ""

    def _origin(self, plan: CapturePlan, now: float) -> str:
        """Whether the plan is its station's, now, and new: '' or why not."""
        pol = self.policy
        if plan.station_id != pol.station_id:
            return f"unknown station: {shown(plan.station_id)} is not this drone's ground station"
        if pol.trusted:
            if plan.signature is None:
                return "unsigned: this drone takes signed plans only"
            if not verify_plan(plan, pol.trusted):
                return "bad signature: the plan was not signed by a key this drone trusts for its station (or was altered)"
        age = now - plan.issued_at_s
        if age > pol.max_age_s:
            return f"stale: issued {age:.0f} s ago (max {pol.max_age_s:.0f} s)"
        if age < -pol.max_clock_skew_s:
            return f"from the future: issued {-age:.0f} s ahead of this drone's clock"
        if plan.plan_seq <= self.last_seq:
            return f"replayed: plan_seq {plan.plan_seq} is not above the last accepted {self.last_seq}"
        return ""

    def _content(self, plan: CapturePlan, start_m) -> str:
        """Whether the station's plan is safe to fly: '' or why not."""
        pol = self.policy
        if len(plan.poses) > pol.max_poses:
            return f"too many poses: {len(plan.poses)} > {pol.max_poses}"
        if plan.speed_mps > pol.max_speed_mps:
            return f"too fast: {plan.speed_mps} m/s > {pol.max_speed_mps} m/s"
        lo, hi = np.asarray(pol.geofence_lo, float), np.asarray(pol.geofence_hi, float)
        pts = [np.asarray(p.position_m, float) for p in plan.poses]
        for i, p in enumerate(pts):
            if np.any(p < lo) or np.any(p > hi):
                return f"outside the geofence: pose {i} at {np.round(p, 2).tolist()}"
            if p[2] < pol.min_alt_m:
                return f"too low: pose {i} at {p[2]:.2f} m (min {pol.min_alt_m} m)"
        boxes = [(np.asarray(b[0], float) - pol.clearance_m, np.asarray(b[1], float) + pol.clearance_m)
                 for b in pol.keep_out]
        legs = ([np.asarray(start_m, float)] if start_m is not None else []) + pts
        for k, (blo, bhi) in enumerate(boxes):
            for i, p in enumerate(pts):
                if np.all(p >= blo) and np.all(p <= bhi):
                    return f"no clearance: pose {i} is inside keep-out box {k}"
            for i in range(len(legs) - 1):
                if _seg_hits_box(legs[i], legs[i + 1], blo, bhi):
                    return f"no clearance: leg {i} crosses keep-out box {k}"
        return ""
