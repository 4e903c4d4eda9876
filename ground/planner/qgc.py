"""A QGroundControl ``.plan`` file of a capture route, for operators to inspect or fly.

Each capture pose becomes a waypoint (MAV_CMD_NAV_WAYPOINT, relative altitude, yaw as the
heading), a gimbal pitch (MAV_CMD_DO_MOUNT_CONTROL) and one photo (MAV_CMD_IMAGE_START_CAPTURE);
transit waypoints are plain waypoints. The mission starts with a take-off and ends with a
return to launch; the flight volume is the inclusion geofence.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from flynerf.shared.geodesy import ned_to_global
from flynerf.shared.geometry import ned_from_world
from flynerf.shared.messages import CapturePose

__all__ = ["qgc_plan", "write_qgc_plan"]

NAV_WAYPOINT, NAV_TAKEOFF, NAV_RTL, DO_MOUNT_CONTROL, IMAGE_START_CAPTURE = 16, 22, 20, 205, 2000
FRAME_MISSION, FRAME_GLOBAL_RELATIVE_ALT = 2, 3


def _latlon(p, home) -> tuple[float, float, float]:
    n, e, d = ned_from_world(np.asarray(p, float))
    lat, lon, _ = ned_to_global(n, e, d, *home)
    return lat, lon, float(-d)


def qgc_plan(poses: list[CapturePose], home: tuple[float, float, float], speed_mps: float,
             geofence=None, takeoff_alt_m: float | None = None) -> dict:
    """``home``: (lat, lon, amsl alt) of the world origin."""
    items = []

    def add(command, frame, params):
        item = {"type": "SimpleItem", "autoContinue": True, "command": command, "doJumpId": len(items) + 1,
                "frame": frame, "params": params}
        if frame == FRAME_GLOBAL_RELATIVE_ALT:
            item.update(Altitude=params[6], AltitudeMode=1)
        items.append(item)

    alt0 = takeoff_alt_m if takeoff_alt_m is not None else (poses[0].position_m[2] if poses else 5.0)
    add(NAV_TAKEOFF, FRAME_GLOBAL_RELATIVE_ALT, [0, 0, 0, None, home[0], home[1], float(alt0)])
    for p in poses:
        lat, lon, alt = _latlon(p.position_m, home)
        add(NAV_WAYPOINT, FRAME_GLOBAL_RELATIVE_ALT, [2.0 if p.capture else 0.0, 0.3, 0, float(p.yaw_deg % 360), lat, lon, alt])
        if p.capture:
            add(DO_MOUNT_CONTROL, FRAME_MISSION, [float(p.pitch_deg), 0, 0, 0, 0, 0, 2])
            add(IMAGE_START_CAPTURE, FRAME_MISSION, [0, 0, 1, 0, 0, 0, 0])
    add(NAV_RTL, FRAME_MISSION, [0, 0, 0, 0, 0, 0, 0])
    fence = []
    if geofence is not None:
        lo, hi = np.asarray(geofence, float)
        corners = [(lo[0], lo[1]), (hi[0], lo[1]), (hi[0], hi[1]), (lo[0], hi[1])]
        fence = [{"version": 1, "inclusion": True,
                  "polygon": [list(_latlon((x, y, 0.0), home)[:2]) for x, y in corners]}]
    return {
        "fileType": "Plan", "version": 1, "groundStation": "FlyNeRF",
        "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": speed_mps,
                    "hoverSpeed": speed_mps, "plannedHomePosition": list(home), "items": items},
        "geoFence": {"version": 2, "circles": [], "polygons": fence},
        "rallyPoints": {"version": 2, "points": []},
    }


def write_qgc_plan(path: Path, poses: list[CapturePose], home, speed_mps: float, geofence=None) -> Path:
    path = Path(path)
    path.write_text(json.dumps(qgc_plan(poses, tuple(home), speed_mps, geofence), indent=1))
    return path
