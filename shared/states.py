"""The onboard agent's states, as ``Status.state`` carries them over the wire."""

from __future__ import annotations

from enum import Enum

__all__ = ["DroneState", "FLIGHT_ENDED"]


class DroneState(str, Enum):
    """What the agent is doing; the value is the wire string."""

    IDLE = "idle"
    STARTING = "starting"
    RECOVERING = "recovering"  #: restarted in the air: holding, then landing
    STREAMING = "streaming"
    TAKEOFF = "takeoff"
    SURVEY = "survey"
    CAPTURING = "capturing"  #: flying a capture plan
    LANDING = "landing"
    DONE = "done"
    WAITING_PLAN = "waiting_plan"
    HOLDING = "holding"  #: the survey flown, hovering where it ended for a plan (one-flight mission)
    ABORTED = "aborted"
    STORE_FULL = "store_full"

    def __str__(self) -> str:
        return self.value


#: the states a flight ends in: everything it captured is in the store (holding: the survey is
#: over and the drone hovers, waiting for a plan)
FLIGHT_ENDED = (DroneState.WAITING_PLAN, DroneState.HOLDING, DroneState.ABORTED)
