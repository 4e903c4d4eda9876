"""What a finished stage shows in the live view (:class:`~flynerf.ground.liveview.LiveView`):
read from the stage's artifacts on disk, never from the mission's memory."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from plyfile import PlyData

from flynerf.ground.planner import LowRegions, Plan, QualityMap

__all__ = ["show_stage"]

log = logging.getLogger(__name__)


def show_stage(view, out: Path, name: str, threshold: float) -> None:
    """Put what stage ``name`` of the mission in ``out`` made into ``view`` (None: no view);
    a view that fails is logged, never raised: it must not stop the mission."""
    if view is None:
        return
    try:
        if name == "filter":
            q, low = QualityMap.load(out / "quality"), LowRegions.load(out)
            view.quality(q.candidates.positions, q.quality, threshold, low.low, low.outlier)
        elif name == "plan":
            p = Plan.load(out)
            view.plan(p.start.tolist(), list(p.poses))
        elif name == "exports":
            for model in ("I", "II"):
                v = PlyData.read(str(out / f"pointcloud_{model}.ply"))["vertex"]
                view.point_cloud(model, np.stack([v["x"], v["y"], v["z"]], 1),
                                 np.stack([v["red"], v["green"], v["blue"]], 1).astype(np.uint8))
        view.note(f"stage {name} done")
    except (OSError, KeyError, ValueError) as e:
        log.warning("live view: %s: %s", name, e)
