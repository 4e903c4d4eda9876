"""The ground station's side of the plan key: sign a CapturePlan, query the drone, read its reply."""

from __future__ import annotations

import fcntl
import json
import os
import time
from pathlib import Path

import zenoh

from flynerf.shared import keys
from flynerf.shared.files import atomic_write
from flynerf.shared.messages import CapturePlan, CapturePose, MessageError, PlanReply, decode, encode
from flynerf.shared.signing import sign_plan

__all__ = ["PlanCounter", "PlanError", "default_counter_path", "make_plan", "send_plan"]


class PlanError(RuntimeError):
    """No answer from the drone (the reply, when there is one, says accepted or why not)."""


def default_counter_path() -> Path:
    """Where a station keeps its plan counter unless told: the user's state folder."""
    return Path(os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state") / "flynerf" / "plan_seq.json"


class PlanCounter:
    """Each drone's last issued ``plan_seq``, persisted in one JSON file (``{drone_id: seq}``).

    The next number is above the last one issued and never below the clock in milliseconds, so a
    second mission, a restarted station and a station whose file was lost all go on above what
    the drone accepted. Taking a number locks the file: missions of one station, in threads or in
    processes, never issue the same one."""

    def __init__(self, path: str | Path | None = None):
        self.path = Path(path) if path is not None else default_counter_path()

    def last(self, drone_id: str) -> int | None:
        return self._read().get(drone_id)

    def next(self, drone_id: str) -> int:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path.with_name(self.path.name + ".lock"), "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            seqs = self._read()
            seq = max(seqs.get(drone_id, -1) + 1, int(time.time() * 1000))
            atomic_write(self.path, json.dumps({**seqs, drone_id: seq}, indent=1))
            return seq

    def _read(self) -> dict[str, int]:
        if not self.path.is_file():
            return {}
        try:
            seqs = json.loads(self.path.read_text())
            if not isinstance(seqs, dict) or not all(isinstance(v, int) for v in seqs.values()):
                raise ValueError("not an object of integers")
        except ValueError as e:
            raise PlanError(f"plan counter {self.path} is unreadable ({e}): fix or remove it "
                            "(the next plan then numbers from the clock)") from None
        return seqs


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
