"""From a quality map to a capture plan: the filter's low regions, then the selected poses
ordered into a safe route from the drone's position. Pure functions on numpy arrays: nothing
here trains or renders, so a plan can be tested (and re-made) from the files alone.

``cfg`` is the mission's configuration (:class:`flynerf.ground.mission.MissionConfig`); these
functions read its planning fields only (threshold, filter, budget, selection, geofence).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flynerf.shared.files import write_json
from flynerf.shared.messages import CapturePose

from .candidates import Candidates
from .filter import FilterConfig, spatial_filter
from .occupancy import OccupancyMap
from .quality import QualityMap
from .route import Budget, LegChecker, plan_route, select_poses

__all__ = ["LowRegions", "Plan", "PlanError", "low_regions", "select", "legs_for", "plan"]


class PlanError(ValueError):
    """No plan can be made from this map: the message says why."""


@dataclass(frozen=True)
class LowRegions:
    """The spatial filter's verdict per candidate; on disk, ``filter.json`` in a mission folder."""

    low: np.ndarray  #: (N,) bool: kept low-quality candidates
    outlier: np.ndarray  #: (N,) bool: abrupt changes, disregarded
    region: np.ndarray  #: (N,) int: low region label (0 = none)
    below: int = 0  #: candidates under the threshold before the filter
    n_regions: int = 0

    FILE = "filter.json"

    def summary(self) -> dict:
        return {"below_threshold": self.below, "outliers_disregarded": int(self.outlier.sum()),
                "low_kept": int(self.low.sum()), "regions": self.n_regions}

    def save(self, root: Path) -> Path:
        return write_json(Path(root) / self.FILE, {"low": self.low.tolist(), "outlier": self.outlier.tolist(),
                                                   "region": self.region.tolist(), "below_threshold": self.below,
                                                   "regions": self.n_regions})

    @classmethod
    def load(cls, root: Path) -> "LowRegions":
        f = json.loads((Path(root) / cls.FILE).read_text())
        region = np.array(f["region"], int)
        return cls(np.array(f["low"], bool), np.array(f["outlier"], bool), region,
                   int(f.get("below_threshold", 0)), int(f.get("regions", len(set(region[region > 0].tolist())))))


@dataclass(frozen=True)
class Plan:
    """The capture plan: its waypoints (transit ones have ``capture=False``) from ``start``, the
    candidates it captures in flight order, and what the route cost; ``plan.json`` on disk."""

    start: np.ndarray  #: (3,) world: where the route begins (the drone, at take-off altitude)
    poses: tuple[CapturePose, ...]
    captured: tuple[int, ...]  #: candidate indices, in flight order
    reachable: np.ndarray  #: (N,) bool: candidates some leg from ``start`` reaches
    path_m: float = 0.0
    flight_s: float = 0.0
    order: str = "2opt"
    dropped: dict = field(default_factory=dict)  #: reason -> count
    path_m_other: float | None = None  #: the same captures in the other order (2-opt / the paper's)

    FILE = "plan.json"

    def summary(self) -> dict:
        other = "subsequent" if self.order == "2opt" else "2opt"
        return {"captures": len(self.captured), "waypoints": len(self.poses), "path_m": round(self.path_m, 1),
                "unreachable_candidates": int((~self.reachable).sum()), "flight_s": round(self.flight_s, 1),
                "dropped": self.dropped, "order": self.order,
                f"path_m_{other}": round(self.path_m_other, 1) if self.path_m_other is not None else None}

    def save(self, root: Path) -> Path:
        return write_json(Path(root) / self.FILE, {
            "start": np.asarray(self.start, float).tolist(), "poses": [p.to_dict() for p in self.poses],
            "candidates": [int(i) for i in self.captured], "reachable": np.asarray(self.reachable, bool).tolist(),
            "path_m": self.path_m, "flight_s": self.flight_s, "order": self.order, "dropped": self.dropped,
            "path_m_other": self.path_m_other})

    @classmethod
    def load(cls, root: Path) -> "Plan":
        b = json.loads((Path(root) / cls.FILE).read_text())
        return cls(np.array(b["start"], float), tuple(CapturePose.from_dict(p, i) for i, p in enumerate(b["poses"])),
                   tuple(int(i) for i in b["candidates"]), np.array(b["reachable"], bool),
                   float(b.get("path_m", 0.0)), float(b.get("flight_s", 0.0)), b.get("order", "2opt"),
                   dict(b.get("dropped", {})), b.get("path_m_other"))


def low_regions(cands: Candidates, quality: np.ndarray, cfg) -> LowRegions:
    """The spatial filter over the candidate lattice (threshold, abrupt changes, region size)."""
    r = spatial_filter(cands.grid(quality), FilterConfig(cfg.threshold, cfg.max_jump, cfg.min_region))
    at = tuple(cands.index.T)
    return LowRegions(r.low[at], r.outlier[at], r.regions[at], int(r.below[at].sum()), r.n_regions)


def select(quality: np.ndarray, region: np.ndarray, positions: np.ndarray, n: int, cameras: np.ndarray, cfg,
           allowed=None) -> list[int]:
    """At most ``n`` candidates to capture from a quality map and its low regions, picked as
    ``cfg.selection`` says (``allowed``: where a selection may look beyond the low regions)."""
    return select_poses(quality, region, positions, n, cfg.pose_spacing_m, within=cfg.selection, cameras=cameras,
                        share=cfg.hybrid_share, allowed=allowed)


def legs_for(occupancy: OccupancyMap | None, cfg) -> LegChecker:
    """The legs a route may fly: inside the geofence, ``clearance_m`` from the NeRF's obstacles."""
    return LegChecker(occupancy, np.array([cfg.geofence_lo, cfg.geofence_hi], float), margin_m=cfg.clearance_m)


def plan(qmap: QualityMap, low: LowRegions, occupancy: OccupancyMap | None, start, cameras, cfg,
         battery_pct: float = 100.0, airborne: bool = False) -> Plan:
    """The capture plan from ``start`` (the drone's position, (3,)): the low regions' poses
    that a leg from it reaches, selected, ordered and cut to the budget (``battery_pct``: the
    drone's charge, from its telemetry; ``cfg.energy`` says what a route costs). ``cameras`` (M, 3):
    where the survey already took pictures (the selection's farthest point starts from them).
    Raises :class:`PlanError` when nothing is left to capture or no route reaches it."""
    start = np.asarray(start, float)
    cands = qmap.candidates
    legs = legs_for(occupancy, cfg)
    reach = legs.reachable(start, cands.positions)
    region = np.where(reach, low.region, 0)
    sel = select(qmap.quality, region, cands.positions, cfg.max_extra, cameras, cfg, allowed=reach)
    if not sel:
        why = (f" ({int(((low.region > 0) & ~reach).sum())} low candidates lie where no leg from the drone reaches)"
               if (low.region > 0).any() else "")
        raise PlanError("no low-quality region survived the filter: nothing to re-capture "
                        f"(the survey may already be good enough, or the threshold too low){why}")
    budget = Budget(max_poses=cfg.max_extra, speed_mps=cfg.speed_mps, energy=cfg.energy, battery_pct=battery_pct,
                    airborne=airborne)
    poses = [cands.poses[i] for i in sel]
    probs = qmap.quality[sel]
    route = plan_route(start, poses, probs, legs, budget, order=cfg.order)
    if not route.captures:
        raise PlanError(f"no flyable route to any of the {len(sel)} selected poses from {start.round(2).tolist()} "
                        f"(dropped: {route.dropped})")
    other = plan_route(start, poses, probs, legs, budget, order="subsequent" if cfg.order == "2opt" else "2opt")
    return Plan(start, tuple(route.poses), tuple(int(sel[k]) for k in route.captures), reach, route.path_m,
                route.flight_s, cfg.order, route.dropped, other.path_m)
