"""Candidate capture poses: a regular grid over configurable bounds, facing a look-at point.

A candidate sits on an ``increment_m`` lattice inside ``lo``..``hi`` (clipped to the flight
volume), at or above ``min_alt_m``, and is kept only where the NeRF's occupancy leaves it
``clearance_m`` of free space. Each keeps its lattice index so that the quality filter can
reason about neighbourhoods.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flynerf.shared.files import write_json

from flynerf.shared.messages import CapturePose
from flynerf.shared.survey import facing

from .occupancy import OccupancyMap

__all__ = ["CandidateConfig", "Candidates", "candidate_grid"]


@dataclass(frozen=True)
class CandidateConfig:
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    increment_m: float = 4.0
    look_at: tuple[float, float, float] = (0.0, 0.0, 0.0)
    min_alt_m: float = 2.0
    clearance_m: float = 1.5
    min_look_distance_m: float = 3.0  #: a camera this close to the look-at point sees nothing useful


@dataclass(frozen=True)
class Candidates:
    """The candidate poses on their lattice; on disk, ``candidates.json`` in a mission folder."""

    positions: np.ndarray  #: (N, 3) world
    index: np.ndarray  #: (N, 3) lattice index
    shape: tuple[int, int, int]  #: the lattice's shape
    poses: list[CapturePose]
    rejected: dict = field(default_factory=dict)  #: reason -> count

    FILE = "candidates.json"

    def __len__(self) -> int:
        return len(self.poses)

    def save(self, root: Path) -> Path:
        return write_json(Path(root) / self.FILE, {"shape": list(self.shape), "rejected": self.rejected,
                                                   "index": np.asarray(self.index).tolist(),
                                                   "poses": [p.to_dict() for p in self.poses]})

    @classmethod
    def load(cls, root: Path) -> "Candidates":
        body = json.loads((Path(root) / cls.FILE).read_text())
        return cls.from_rows(body["poses"], body["index"], body["shape"], body["rejected"])

    @classmethod
    def from_rows(cls, poses: list[dict], index, shape, rejected: dict) -> "Candidates":
        """From their JSON form (pose dicts, lattice indices): what a saved table reads back as."""
        ps = [CapturePose.from_dict(p, i) for i, p in enumerate(poses)]
        return cls(np.array([p.position_m for p in ps], float).reshape(-1, 3), np.array(index, int).reshape(-1, 3),
                   tuple(shape), ps, dict(rejected))

    def grid(self, values, fill=np.nan) -> np.ndarray:
        """Scatter per-candidate ``values`` onto the lattice (``fill`` where no candidate)."""
        g = np.full(self.shape, fill, dtype=float)
        g[tuple(self.index.T)] = values
        return g


def candidate_grid(cfg: CandidateConfig, occupancy: OccupancyMap | None, flight_volume=None) -> Candidates:
    lo, hi = np.asarray(cfg.lo, float), np.asarray(cfg.hi, float)
    if flight_volume is not None:
        fv = np.asarray(flight_volume, float)
        lo, hi = np.maximum(lo, fv[0]), np.minimum(hi, fv[1])
    lo[2] = max(lo[2], cfg.min_alt_m)
    if np.any(hi < lo) or cfg.increment_m <= 0:
        raise ValueError(f"candidate bounds are empty (lo {lo}, hi {hi}) or increment {cfg.increment_m} <= 0")
    axes = [np.arange(lo[i], hi[i] + 1e-9, cfg.increment_m) for i in range(3)]
    # centre the lattice in the box
    axes = [a + 0.5 * ((hi[i] - lo[i]) - (a[-1] - a[0])) for i, a in enumerate(axes)]
    shape = tuple(len(a) for a in axes)
    idx = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1).reshape(-1, 3)
    pos = np.stack([axes[i][idx[:, i]] for i in range(3)], -1)
    rejected = {}
    keep = np.linalg.norm(pos - np.asarray(cfg.look_at), axis=1) >= cfg.min_look_distance_m
    rejected["too close to the look-at point"] = int((~keep).sum())
    if occupancy is not None:
        free = occupancy.is_free(pos, cfg.clearance_m)
        rejected["inside or near the NeRF's occupancy"] = int((keep & ~free).sum())
        keep &= free
    pos, idx = pos[keep], idx[keep]
    poses = [facing(p, cfg.look_at) for p in pos]
    return Candidates(pos, idx, shape, poses, rejected)
