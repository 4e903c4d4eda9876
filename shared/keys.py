"""Zenoh key expressions of the protocol, all under ``flynerf/<drone_id>/``.

Several drones and several ground stations share one Zenoh network: every key carries the
drone id, and a ground station subscribes to one drone or to ``*`` for all of them.

=====================================  ===========  ==========================================
key                                    direction    what
=====================================  ===========  ==========================================
``flynerf/<d>/frame``                  drone->gnd   :class:`Frame`, reliable, never dropped
``flynerf/<d>/telemetry``              drone->gnd   :class:`Telemetry`, latest wins
``flynerf/<d>/status``                 drone->gnd   :class:`Status`
``flynerf/<d>/store/<flight>/<seq>``   query        one stored frame, answered from disk
``flynerf/<d>/store/<flight>/index``   query        :class:`StoreIndex` of a flight
``flynerf/<d>/plan``                   query        :class:`CapturePlan` in, :class:`PlanReply` out
``flynerf/<d>/alive``                  liveliness   the drone's liveliness token
=====================================  ===========  ==========================================
"""

from __future__ import annotations

from .messages import MAX_SEQ, MessageError, check_id, shown

__all__ = [
    "ROOT",
    "frame",
    "telemetry",
    "status",
    "store_queryable",
    "store_frame",
    "store_index",
    "plan",
    "alive",
    "drone_of",
    "parse_store_key",
]

ROOT = "flynerf"


def _d(drone_id: str) -> str:
    return drone_id if drone_id == "*" else check_id(drone_id, "drone_id")


def frame(drone_id: str) -> str:
    return f"{ROOT}/{_d(drone_id)}/frame"


def telemetry(drone_id: str) -> str:
    return f"{ROOT}/{_d(drone_id)}/telemetry"


def status(drone_id: str) -> str:
    return f"{ROOT}/{_d(drone_id)}/status"


def store_queryable(drone_id: str) -> str:
    """What the drone's store declares: every flight, every frame and index."""
    return f"{ROOT}/{_d(drone_id)}/store/**"


def store_frame(drone_id: str, flight_id: str, seq: int) -> str:
    if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq <= MAX_SEQ:
        raise MessageError(f"seq must be an integer in [0, {MAX_SEQ}], got {shown(seq)}")
    return f"{ROOT}/{_d(drone_id)}/store/{check_id(flight_id, 'flight_id')}/{seq}"


def store_index(drone_id: str, flight_id: str) -> str:
    return f"{ROOT}/{_d(drone_id)}/store/{check_id(flight_id, 'flight_id')}/index"


def plan(drone_id: str) -> str:
    return f"{ROOT}/{_d(drone_id)}/plan"


def alive(drone_id: str) -> str:
    return f"{ROOT}/{_d(drone_id)}/alive"


def drone_of(key: str) -> str:
    """The drone id in a protocol key; raises MessageError for a key outside the protocol."""
    parts = str(key).split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        raise MessageError(f"key {shown(key)} is not a flynerf key")
    return check_id(parts[1], "drone_id in key")


def parse_store_key(key: str) -> tuple[str, str, int | None]:
    """(drone_id, flight_id, seq) of a store query key; seq is None for the index."""
    parts = str(key).split("/")
    if len(parts) != 5 or parts[0] != ROOT or parts[2] != "store":
        raise MessageError(f"key {shown(key)} is not a store key")
    drone, flight, last = check_id(parts[1], "drone_id"), check_id(parts[3], "flight_id"), parts[4]
    if last == "index":
        return drone, flight, None
    # ASCII digits only ('²'.isdigit() holds, int('²') raises), and few enough for MAX_SEQ
    if not (last.isascii() and last.isdigit() and len(last) <= len(str(MAX_SEQ))) or int(last) > MAX_SEQ:
        raise MessageError(f"store key {shown(key)} must end in a sequence number in [0, {MAX_SEQ}] or 'index'")
    return drone, flight, int(last)
