"""A hostile peer on the drone's network, over real Zenoh sessions: each message below once
stopped a thread or poisoned the ground (a plan thread killed by a refusal too long to encode,
the store thread by a key ``int()`` cannot read, ingest by a sequence number near 2**53, the
training set by a truncated JPEG or a frame of another size, housekeeping by one OSError).
Each is sent for real; afterwards the link must still serve and nothing bad is on disk."""

import json
import time

import msgpack
import numpy as np
import pytest

from flynerf.ground.ingest import Ingest
from flynerf.onboard.link import DroneLink
from flynerf.onboard.store import CaptureStore
from flynerf.shared import keys
from flynerf.shared.codec import encode_jpeg
from flynerf.shared.messages import (CapturePlan, CapturePose, Frame, Intrinsics, MessageError, PlanReply, Status,
                                     decode, encode)
from flynerf.shared.zconfig import ZenohSettings, open_session

from ..conftest import free_port, wait_for

INTR = Intrinsics(32, 24, 30.0, 30.0, 16.0, 12.0)


def _frame(seq: int, intr: Intrinsics = INTR, image: bytes | None = None) -> Frame:
    img = image if image is not None else encode_jpeg(
        (np.random.default_rng(seq).random((intr.height, intr.width, 3)) * 255).astype(np.uint8), 90)
    return Frame("d1", "f1", seq, 1.0 + seq, (0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0), intr, img)


def _plan() -> CapturePlan:
    return CapturePlan("d1", "p1", 1, 1.0, "ground1", (CapturePose((1.0, 2.0, 3.0), 0.0, 0.0),))


@pytest.fixture
def link_pair(tmp_path):
    """A drone link (a store holding frame 0, a plan handler that accepts) and a ground session."""
    port = free_port()
    with open_session(ZenohSettings.loopback(port, listen=True)) as ds, \
            open_session(ZenohSettings.loopback(port, listen=False)) as gs:
        store = CaptureStore(tmp_path / "store")
        store.put("f1", 0, encode(_frame(0)))
        link = DroneLink(ds, "d1", store, plan_handler=lambda p: PlanReply("d1", p.plan_id, True, "ok"))
        try:
            # the two sessions connect in the background: a query sent before they have reaches no one
            wait_for(lambda: any(r.ok is not None for r in gs.get(keys.store_frame("d1", "f1", 0), timeout=1)),
                     20, "the drone's store queryable")
            yield ds, gs, link
        finally:
            link.close()


def _plan_reply(gs, payload: bytes) -> PlanReply:
    replies = [r for r in gs.get(keys.plan("d1"), payload=payload, timeout=5) if r.ok is not None]
    assert len(replies) == 1, "the drone must answer every plan query"
    return decode(replies[0].ok.payload.to_bytes(), PlanReply)


@pytest.mark.timeout(60)
def test_a_plan_whose_refusal_would_be_too_long_is_refused_and_the_plan_thread_lives(link_pair):
    _, gs, link = link_pair
    body = msgpack.unpackb(encode(_plan()), raw=False)
    for field, value in (("type", "x" * 2000), ("drone_id", "é" * 3000), ("plan_id", "p" * 5000), ("v", "9" * 4000)):
        reply = _plan_reply(gs, msgpack.packb({**body, field: value}, use_bin_type=True))
        assert not reply.accepted and len(reply.reason) <= 1024, (field, len(reply.reason))
    assert _plan_reply(gs, encode(_plan())).accepted  # the plan thread still serves
    print("FAULT", json.dumps({"test": "over-long plan fields", "sent": 4, "answered": 4, "then a valid plan": "accepted"}))


@pytest.mark.timeout(60)
def test_a_store_key_int_cannot_read_is_refused_and_the_store_thread_lives(link_pair):
    _, gs, link = link_pair
    for last in ("\u00b2", "1" * 4300, "\u0661\u0662", "99999999999"):
        replies = list(gs.get(f"flynerf/d1/store/f1/{last}", timeout=5))
        assert replies and all(r.ok is None for r in replies), last
    ok = [r for r in gs.get(keys.store_frame("d1", "f1", 0), timeout=5) if r.ok is not None]
    assert len(ok) == 1 and decode(ok[0].ok.payload.to_bytes(), Frame).seq == 0  # still served
    print("FAULT", json.dumps({"test": "unreadable store keys", "sent": 4, "refused": 4, "then frame 0": "served"}))


@pytest.mark.timeout(60)
def test_a_sequence_number_near_2_53_is_refused_and_gaps_are_looked_for_in_a_window(tmp_path):
    with pytest.raises(MessageError, match="last_seq"):
        decode(msgpack.packb({**msgpack.unpackb(encode(Status("d1", 1.0, "survey", "f1", 3, 4)), raw=False),
                              "last_seq": 2**53 - 1}, use_bin_type=True))
    with pytest.raises(MessageError, match="seq"):
        decode(msgpack.packb({**msgpack.unpackb(encode(_frame(0)), raw=False), "seq": 2**40}, use_bin_type=True))
    port = free_port()
    with open_session(ZenohSettings.loopback(port, listen=True)) as ds, \
            open_session(ZenohSettings.loopback(port, listen=False)) as gs:
        ing = Ingest(gs, tmp_path / "ground", ("d1",)).start()
        try:
            wait_for(lambda: ds.declare_publisher(keys.status("d1")).matching_status.matching, 10, "the ground")
            pub = ds.declare_publisher(keys.status("d1"))
            pub.put(encode(Status("d1", 1.0, "survey", "f1", 9_999_999, 0)))  # the highest a flight may have
            wait_for(lambda: ("d1", "f1") in ing.missing(), 10, "the announced flight")
            t = time.perf_counter()
            gaps = ing.missing()[("d1", "f1")]
            took = time.perf_counter() - t
            assert gaps[0] == 0 and len(gaps) <= 1024 and took < 1.0  # a window, not range(10**7)
        finally:
            ing.stop()
    print("FAULT", json.dumps({"test": "huge sequence numbers", "2**53 status": "refused", "gaps listed": len(gaps),
                               "missing_s": round(took, 4)}))


@pytest.mark.timeout(60)
def test_a_truncated_jpeg_or_a_frame_of_another_size_is_refused_and_never_written(tmp_path):
    port = free_port()
    good = encode(_frame(0))
    whole = _frame(1).image
    truncated = encode(_frame(1, image=whole[: len(whole) // 2]))
    bigger = encode(_frame(2, Intrinsics(64, 48, 60.0, 60.0, 32.0, 24.0)))
    with open_session(ZenohSettings.loopback(port, listen=True)) as ds, \
            open_session(ZenohSettings.loopback(port, listen=False)) as gs:
        ing = Ingest(gs, tmp_path / "ground", ("d1",)).start()
        try:
            pub = ds.declare_publisher(keys.frame("d1"))
            wait_for(lambda: pub.matching_status.matching, 10, "the ground")
            for raw in (good, truncated, bigger):
                pub.put(raw)
            wait_for(lambda: ing.stats.written + ing.stats.rejected >= 3, 10, "three frames handled")
            assert ing.stats.written == 1 and ing.stats.rejected == 2, ing.stats.to_dict()
            reasons = " ".join(ing.stats.last_reasons)
            assert "image does not decode" in reasons and "this flight's frames are 32x24" in reasons
            pub.put(encode(_frame(3)))
            wait_for(lambda: ing.stats.written == 2, 10, "a good frame after the bad ones")
        finally:
            ing.stop()
    images = sorted(p.name for p in (tmp_path / "ground" / "d1" / "f1" / "images").iterdir())
    assert images == ["frame_000000.jpg", "frame_000003.jpg"]  # nothing of the bad ones on disk
    print("FAULT", json.dumps({"test": "bad images", "sent": 2, "refused": 2, "written": 0, "then a good frame": "written"}))


@pytest.mark.timeout(60)
def test_an_oserror_in_housekeeping_is_counted_and_gap_recovery_goes_on(tmp_path):
    """The stats file's path is a folder: every flush raises IsADirectoryError, a real OSError.
    Housekeeping must outlive it and still fetch a frame the stream missed."""
    port = free_port()
    (tmp_path / "ground" / "ingest_stats.json").mkdir(parents=True)
    with open_session(ZenohSettings.loopback(port, listen=True)) as ds, \
            open_session(ZenohSettings.loopback(port, listen=False)) as gs:
        store = CaptureStore(tmp_path / "store")
        for seq in (0, 1):
            store.put("f1", seq, encode(_frame(seq)))
        link = DroneLink(ds, "d1", store)
        ing = Ingest(gs, tmp_path / "ground", ("d1",), gap_grace_s=0.1).start()
        try:
            wait_for(lambda: link.ground_listening(), 10, "the ground")
            time.sleep(1.0)  # a few flushes fail first
            link.publish_frame(store.get("f1", 1))  # frame 0 never streamed: a gap below 1
            wait_for(lambda: ing.stats.written == 2, 15, "frame 0 fetched from the store")
            errors = dict(ing.stats.thread_errors)
            assert errors.get("housekeeping: IsADirectoryError", 0) >= 1, errors
        finally:
            ing.stop()  # its last flush fails too: logged, not raised
            link.close()
    print("FAULT", json.dumps({"test": "OSError in housekeeping", "errors_counted": errors, "gap": "fetched"}))


@pytest.mark.timeout(60)
def test_after_an_abort_a_plan_is_taken_only_once_the_vehicle_is_disarmed_on_the_ground(tmp_path):
    """A plan arriving while an aborted flight is still coming down is refused with the reason;
    once the vehicle's telemetry says disarmed on the ground, the same plan is accepted. (The
    vehicle's state here is what the telemetry would say; the plan goes over real Zenoh.)"""
    import asyncio

    from flynerf.onboard.flight import Flight
    from flynerf.onboard.plans import PlanGate, PlanPolicy
    from flynerf.onboard.pose import PoseBuffer
    from flynerf.onboard.service import AgentService, ServiceConfig
    from flynerf.onboard.stream import FrameStreamer
    from flynerf.shared.states import DroneState

    port = free_port()
    with open_session(ZenohSettings.loopback(port, listen=True)) as ds, \
            open_session(ZenohSettings.loopback(port, listen=False)) as gs:
        store = CaptureStore(tmp_path / "store")
        link = DroneLink(ds, "d1", store)
        flight = Flight()
        svc = AgentService(ServiceConfig("d1"), flight, PoseBuffer(), lambda m: None, INTR, link,
                           FrameStreamer(store, None, "d1", "survey", status_period_s=0),
                           PlanGate(PlanPolicy(station_id="ground1", geofence_lo=(-20, -20, 0), geofence_hi=(20, 20, 20))))
        loop = asyncio.new_event_loop()
        try:
            svc._loop, svc._queue = loop, asyncio.Queue()
            svc.streamer.state = DroneState.ABORTED
            flight.state.armed, flight.state.in_air, flight.state.position_m = True, True, (0.0, 0.0, 5.0)
            # the sessions connect in the background: wait until an (empty, so malformed) plan is answered
            wait_for(lambda: any(r.ok is not None for r in gs.get(keys.plan("d1"), payload=b"", timeout=1)),
                     20, "the drone's plan queryable")
            plan = encode(CapturePlan("d1", "p1", 1, time.time(), "ground1", (CapturePose((1.0, 2.0, 3.0), 0.0, 0.0),)))
            reply = _plan_reply(gs, plan)
            assert not reply.accepted and "not yet disarmed on the ground" in reply.reason
            flight.state.armed, flight.state.in_air, flight.state.position_m = False, False, (0.0, 0.0, 0.0)
            assert _plan_reply(gs, plan).accepted
        finally:
            loop.close()
            link.close()


@pytest.mark.timeout(60)
def test_a_query_the_link_fails_to_answer_is_counted_and_reaches_the_ground_in_the_status(link_pair, tmp_path):
    from flynerf.onboard.stream import FrameStreamer

    _, gs, link = link_pair
    (tmp_path / "store" / "f1" / "00000000.msgpack").unlink()  # the index holds it, the disk no longer does
    replies = list(gs.get(keys.store_frame("d1", "f1", 0), timeout=5))
    assert replies and all(r.ok is None for r in replies)  # answered with an error, not left hanging
    assert link.errors == {"store: FileNotFoundError": 1}
    streamer = FrameStreamer(link.store, link, "d1", "f1", status_period_s=0.1)
    try:
        with Ingest(gs, tmp_path / "ground", ("d1",)) as ing:
            wait_for(lambda: (st := ing.statuses.get("d1")) is not None and st.link_errors == 1, 10,
                     "the drone's status with its link error count")
    finally:
        streamer.close()
