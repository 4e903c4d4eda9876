"""The ground station's side of the plan key: sign a CapturePlan, query the drone, read its reply."""

from __future__ import annotations

import time

import zenoh

from flynerf.shared import keys
from flynerf.shared.messages import CapturePlan, CapturePose, MessageError, PlanReply, decode, encode
from flynerf.shared.signing import sign_plan

__all__ = ["PlanError", "make_plan", "send_plan"]


class PlanError(RuntimeError):
    """No answer from the drone (the reply, when there is one, says accepted or why not)."""


def make_plan(drone_id: str, plan_id: str, plan_seq: int, station_id: str, poses: list[CapturePose],
              speed_mps: float, key=None, issued_at_s: float | None = None) -> CapturePlan:
    """The plan, signed with ``key`` (the station's Ed25519 private key) when one is given."""
    plan = CapturePlan(drone_id, plan_id, plan_seq, time.time() if issued_at_s is None else issued_at_s,
                       station_id, tuple(poses), speed_mps)
    return sign_plan(plan, key) if key is not None else plan


def send_plan(session: zenoh.Session, plan: CapturePlan, timeout_s: float = 10.0) -> PlanReply:
    """Send ``plan`` to its drone and return the drone's reply."""
    deadline = time.monotonic() + timeout_s
    last = "no reply"
    while time.monotonic() < deadline:
        replies = session.get(keys.plan(plan.drone_id), payload=encode(plan),
                              timeout=max(0.5, deadline - time.monotonic()))
        for r in replies:
            if r.ok is None:
                last = f"error reply: {r.err.payload.to_bytes().decode(errors='replace')}"
                continue
            try:
                return decode(r.ok.payload.to_bytes(), PlanReply, drone_id=plan.drone_id)
            except MessageError as e:
                last = f"malformed reply: {e}"
        time.sleep(0.2)  # nobody answered yet (the drone's queryable may not be declared yet)
    raise PlanError(f"plan {plan.plan_id}: drone {plan.drone_id} did not answer within {timeout_s:.0f} s ({last})")
