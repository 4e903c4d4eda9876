"""The drone's side of the Zenoh link.

Frames go out on a reliable publisher with blocking congestion control: when the network is
slow the capture loop waits rather than Zenoh dropping a frame. The capture store answers
``store/<flight>/<seq>`` and ``store/<flight>/index`` queries from disk, so any frame the
ground missed can be fetched again. A liveliness token announces the drone. Queries are served
on a thread of our own, never inside a Zenoh callback.
"""

from __future__ import annotations

import logging
import threading
from collections import Counter
from typing import Callable

import zenoh

from flynerf.shared import keys
from flynerf.shared.messages import (CapturePlan, MessageError, PlanReply, Status, StoreIndex, Telemetry, decode, encode,
                                     shown)

from .store import CaptureStore

__all__ = ["DroneLink"]

log = logging.getLogger(__name__)

PlanHandler = Callable[[CapturePlan], PlanReply]


class DroneLink:
    """Publishes frames, telemetry and status of one drone; serves its store and plan key."""

    def __init__(self, session: zenoh.Session, drone_id: str, store: CaptureStore,
                 plan_handler: PlanHandler | None = None):
        self.session = session
        self.drone_id = drone_id
        self.store = store
        self.plan_handler = plan_handler
        self.served = 0
        self.plans_rejected = 0
        self.errors: Counter = Counter()  #: queries that failed, by queryable and exception
        self._frames = session.declare_publisher(
            keys.frame(drone_id),
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )
        self._status = session.declare_publisher(
            keys.status(drone_id),
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )
        self._telemetry = session.declare_publisher(
            keys.telemetry(drone_id), congestion_control=zenoh.CongestionControl.DROP
        )
        self._store_q = session.declare_queryable(keys.store_queryable(drone_id))
        self._plan_q = session.declare_queryable(keys.plan(drone_id))
        self._token = session.liveliness().declare_token(keys.alive(drone_id))
        self._threads = [
            threading.Thread(target=self._serve_store, name="store-queryable", daemon=True),
            threading.Thread(target=self._serve_plans, name="plan-queryable", daemon=True),
        ]
        for t in self._threads:
            t.start()

    # -- publishing

    def publish_frame(self, raw: bytes) -> None:
        """Publish an encoded frame that is already in the store."""
        self._frames.put(raw)

    def publish_status(self, status: Status) -> None:
        self._status.put(encode(status))

    def publish_telemetry(self, telemetry: Telemetry) -> None:
        self._telemetry.put(encode(telemetry))

    def ground_listening(self) -> bool:
        """Whether any subscriber matches the frame key right now."""
        return bool(self._frames.matching_status.matching)

    # -- serving

    def _serve_store(self) -> None:
        self._serve(self._store_q, self._answer_store, "store")

    def _serve(self, queryable, answer: Callable, what: str) -> None:
        """Answer ``queryable``'s queries until it is undeclared; a query that makes ``answer``
        fail is answered with an error, counted in ``errors`` and logged: the next one is served."""
        try:
            for query in queryable:
                with query:
                    try:
                        answer(query)
                    except Exception as e:  # any payload, any bug, a reply Zenoh refuses: this thread outlives it
                        self.errors[f"{what}: {type(e).__name__}"] += 1
                        log.warning("%s query on %s failed: %s", what, shown(str(query.key_expr)), shown(str(e), 200))
                        try:
                            query.reply_err(f"{what} query failed: {type(e).__name__}".encode())
                        except zenoh.ZError:
                            pass
        except zenoh.ZError:
            pass  # undeclared: the link is closing

    def _answer_store(self, query) -> None:
        key = str(query.key_expr)
        try:
            drone, flight, seq = keys.parse_store_key(key)
        except MessageError as e:
            query.reply_err(str(e).encode())
            return
        if seq is None:
            query.reply(key, encode(StoreIndex(drone, flight, tuple(self.store.seqs(flight)))))
            return
        data = self.store.get(flight, seq)
        if data is None:
            query.reply_err(f"frame {flight}/{seq} is not in the store".encode())
            return
        query.reply(key, data)
        self.served += 1

    def _serve_plans(self) -> None:
        self._serve(self._plan_q, lambda q: q.reply(keys.plan(self.drone_id), encode(self._answer_plan(q))), "plan")

    def _answer_plan(self, query) -> PlanReply:
        raw = query.payload.to_bytes() if query.payload is not None else b""
        try:
            plan = decode(raw, CapturePlan, drone_id=self.drone_id)
        except MessageError as e:
            self.plans_rejected += 1
            return PlanReply(self.drone_id, "", False, f"malformed plan: {e}")
        if self.plan_handler is None:
            self.plans_rejected += 1
            return PlanReply(self.drone_id, plan.plan_id, False, "this agent takes no plans")
        try:
            return self.plan_handler(plan)
        except Exception as e:  # a handler bug must still answer, never leave the station waiting
            log.exception("plan handler failed")
            return PlanReply(self.drone_id, plan.plan_id, False, f"plan handler failed: {e}")

    def close(self) -> None:
        for decl in (self._token, self._store_q, self._plan_q, self._frames, self._status, self._telemetry):
            try:
                decl.undeclare()
            except zenoh.ZError:
                pass
        for t in self._threads:
            t.join(timeout=2.0)

    def __enter__(self) -> "DroneLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
