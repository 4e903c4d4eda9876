"""The mission's side of the drone link: waiting for a flight to end with every frame in, and
the drone's position from its telemetry. The drone is reached only through :class:`Ingest`."""

from __future__ import annotations

import threading
import time
from typing import Callable

import numpy as np

from flynerf.shared.states import FLIGHT_ENDED, DroneState

from .stages import MissionError, MissionStopped

__all__ = ["DroneLink"]


class DroneLink:
    """What the mission knows of drone ``drone_id`` through ``ingest`` (None: no link; every
    call that needs one says so)."""

    def __init__(self, ingest, drone_id: str, stop: threading.Event, say: Callable[[str], None] = print):
        self.ingest = ingest
        self.drone_id = drone_id
        self.stop = stop
        self.say = say

    def need(self, what: str) -> None:
        if self.ingest is None:
            raise MissionError(f"{what} needs the drone link (ground session), and none was given")

    def wait_flight(self, flight_id: str, timeout_s: float) -> dict:
        """Until the drone says flight ``flight_id`` ended and every one of its frames is in."""
        self.need(f"waiting for flight {flight_id}")
        ing, did = self.ingest, self.drone_id
        deadline = time.monotonic() + timeout_s
        last_note = 0.0
        ended_at = None
        while time.monotonic() < deadline:
            if self.stop.is_set():
                raise MissionStopped(f"stopped while waiting for flight {flight_id}")
            st = ing.statuses.get(did)
            if st is not None and st.flight_id == flight_id and st.state in FLIGHT_ENDED:
                ended_at = ended_at or time.time()
                if self.flight_over(flight_id):
                    n = ing.frames(did, flight_id)
                    ing.flush()
                    if st.state == DroneState.ABORTED:
                        self.say(f"flight {flight_id} aborted on the drone: {st.message}")
                    if n == 0:
                        raise MissionError(f"flight {flight_id} brought no frames ({st.state}: {st.message})")
                    t = ing.telemetry.get(did)
                    return {"frames": n, "drone_state": st.state.value, "drone_message": st.message,
                            "ended_at": round(ended_at, 3), "frames_in_s": round(time.time() - ended_at, 2),
                            "battery_pct": round(t.battery_pct, 1) if t is not None else None}
            if time.monotonic() - last_note > 5:
                n = ing.frames(did, flight_id)
                self.say(f"  waiting for flight {flight_id}: drone {st.state if st else 'not heard yet'}, "
                         f"{n} frames in")
                last_note = time.monotonic()
            time.sleep(0.2)
        raise MissionError(f"flight {flight_id} did not finish within {timeout_s:.0f} s")

    def flight_over(self, flight_id: str) -> bool:
        """Whether the drone says flight ``flight_id`` ended and every one of its frames is in."""
        st = self.status()
        return (st is not None and st.flight_id == flight_id and st.state in FLIGHT_ENDED
                and self.ingest.frames(self.drone_id, flight_id) == st.last_seq + 1
                and not self.ingest.missing().get((self.drone_id, flight_id)))

    def status(self):
        """The drone's latest Status (None: not heard yet, or no link)."""
        return self.ingest.statuses.get(self.drone_id) if self.ingest is not None else None

    def heard(self, wait_s: float):
        """The drone's latest Status, waiting up to ``wait_s`` for a first one (a station just
        started has heard nothing yet); None if none came."""
        deadline = time.monotonic() + wait_s
        while (st := self.status()) is None and time.monotonic() < deadline and not self.stop.is_set():
            time.sleep(0.1)
        return st

    def telemetry(self, wait_s: float, ok: Callable = lambda t: True):
        """The drone's latest telemetry for which ``ok`` holds, waiting up to ``wait_s``; None if none came."""
        deadline = time.monotonic() + wait_s
        while True:
            t = self.ingest.telemetry.get(self.drone_id) if self.ingest is not None else None
            if t is not None and ok(t):
                return t
            if time.monotonic() > deadline:
                return None
            time.sleep(0.1)

    def start_position(self, min_alt_m: float) -> np.ndarray:
        """Where the drone is; on the ground, the point above it at ``min_alt_m``, since it
        takes off straight up."""
        self.need("planning from the drone's position")
        t = self.telemetry(15)
        if t is None:
            raise MissionError(f"no telemetry from {self.drone_id} within 15 s: cannot plan from its position")
        p = np.array(t.position_m, float)
        if not t.in_air:
            p[2] = max(p[2], min_alt_m)
        return p
