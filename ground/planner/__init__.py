"""Adaptive re-capture: candidates, quality map, the low-quality filter and the capture route."""

from .candidates import CandidateConfig, Candidates, candidate_grid
from .filter import FilterConfig, FilterResult, spatial_filter
from .occupancy import OccupancyMap, nerf_density_fn
from .qgc import qgc_plan, write_qgc_plan
from .route import Budget, LegChecker, Route, farthest_point, plan_route, select_poses

__all__ = ["CandidateConfig", "Candidates", "candidate_grid", "FilterConfig", "FilterResult", "spatial_filter",
           "OccupancyMap", "nerf_density_fn", "qgc_plan", "write_qgc_plan", "Budget", "LegChecker", "Route",
           "farthest_point", "plan_route", "select_poses"]
