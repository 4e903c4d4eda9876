"""Adaptive re-capture: candidates, quality map, the low-quality filter and the capture route."""

from .candidates import CandidateConfig, Candidates, candidate_grid
from .filter import FilterConfig, FilterResult, spatial_filter
from .occupancy import OccupancyMap, nerf_density_fn
from .plan import LowRegions, Plan, PlanError, legs_for, low_regions, plan, select
from .qgc import qgc_plan, write_qgc_plan
from .quality import QualityMap, score_candidates
from .route import Budget, LegChecker, Route, farthest_point, plan_route, select_poses

__all__ = ["CandidateConfig", "Candidates", "candidate_grid", "FilterConfig", "FilterResult", "spatial_filter",
           "OccupancyMap", "nerf_density_fn", "LowRegions", "Plan", "PlanError", "legs_for", "low_regions", "plan",
           "select", "qgc_plan", "write_qgc_plan", "QualityMap", "score_candidates", "Budget", "LegChecker", "Route",
           "farthest_point", "plan_route", "select_poses"]
