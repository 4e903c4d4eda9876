import math

import msgpack
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flynerf.shared import keys
from flynerf.shared.codec import decode_depth_png, decode_jpeg, encode_depth_png, encode_jpeg
from flynerf.shared.messages import (
    SCHEMA_VERSION,
    CapturePlan,
    CapturePose,
    Frame,
    Intrinsics,
    MessageError,
    PlanReply,
    Status,
    Telemetry,
    decode,
    encode,
)


def make_frame(**kw) -> Frame:
    rgb = np.random.default_rng(0).integers(0, 255, (24, 32, 3), dtype=np.uint8)
    base = dict(
        drone_id="d1", flight_id="f1", seq=3, t_capture_s=1.7e9, position_m=(1.0, 2.0, 3.0),
        quat_wxyz=(1.0, 0.0, 0.0, 0.0), intrinsics=Intrinsics(32, 24, 30.0, 30.0, 16.0, 12.0),
        image=encode_jpeg(rgb),
    )
    base.update(kw)
    return Frame(**base)


def wire(frame: Frame) -> dict:
    return msgpack.unpackb(encode(frame), raw=False)


def repack(d: dict) -> bytes:
    return msgpack.packb(d, use_bin_type=True)


def test_frame_round_trip():
    f = make_frame(depth=encode_depth_png(np.full((24, 32), 2.5)))
    assert decode(encode(f)) == f


def test_all_types_round_trip():
    msgs = [
        Telemetry("d1", 1.0, (0, 0, 1), (0, 0, 0), (1, 0, 0, 0), 80.0, True, True, "OFFBOARD"),
        Telemetry("d1", 1.0, (0, 0, 1), (0, 0, 0), (1, 0, 0, 0), 80.0, True, True, "OFFBOARD", (47.39, 8.54, 488.0)),
        CapturePlan("d1", "p1", 4, 2.0, "gs1", (CapturePose((1, 2, 3), 90.0, -10.0),), 1.5, b"sig"),
        PlanReply("d1", "p1", False, "outside geofence"),
        Status("d1", 3.0, "streaming", "f1", 10, 11, ""),
    ]
    for m in msgs:
        assert decode(encode(m)) == m


@given(st.integers(0, 10_000_000), st.floats(0, 2e9, allow_nan=False))  # MAX_SEQ: a flight's frames at most
def test_frame_round_trip_property(seq, t):
    f = make_frame(seq=seq, t_capture_s=t)
    assert decode(encode(f), Frame) == f


@pytest.mark.parametrize(
    "mutate, reason",
    [
        (lambda d: d.update(v=SCHEMA_VERSION + 1), "schema version"),
        (lambda d: d.update(type="nonsense"), "unknown message type"),
        (lambda d: d.update(seq=-1), "'seq'"),
        (lambda d: d.update(seq="3"), "'seq' must be an integer"),
        (lambda d: d.update(position_m=[1.0, math.nan, 0.0]), "finite"),
        (lambda d: d.update(position_m=[1.0, 2.0]), "list of 3"),
        (lambda d: d.update(quat_wxyz=[1.0, 1.0, 0.0, 0.0]), "not unit"),
        (lambda d: d.update(image=b"not a jpeg"), "not JPEG"),
        (lambda d: d.update(image=b""), "empty"),
        (lambda d: d["intrinsics"].update(width=64), "intrinsics say 64x24"),
        (lambda d: d["intrinsics"].update(fx=math.inf), "finite"),
        (lambda d: d.update(drone_id="../etc"), "may only use"),
        (lambda d: d.pop("flight_id"), "'flight_id'"),
        (lambda d: d.update(image=b"\xff\xd8" + b"\x00" * (25 * 2**20)), "over the cap"),
    ],
)
def test_frame_rejects(mutate, reason):
    d = wire(make_frame())
    mutate(d)
    with pytest.raises(MessageError, match=reason):
        decode(repack(d))


@pytest.mark.parametrize("origin, reason", [([95.0, 8.0, 400.0], "latitude"), ([47.0, 8.0], "list of 3"),
                                            ([47.0, 8.0, 1e6], "altitude"), ([47.0, math.nan, 1.0], "finite")])
def test_telemetry_origin_checked(origin, reason):
    d = Telemetry("d1", 1.0, (0, 0, 1), (0, 0, 0), (1, 0, 0, 0), 80.0, True, True, "OFFBOARD").to_wire()
    assert "origin_lla" not in d  # no global fix yet: the field is left out (older stations read it)
    d.update(v=SCHEMA_VERSION, type="telemetry", origin_lla=origin)
    with pytest.raises(MessageError, match=reason):
        decode(repack(d))


@pytest.mark.parametrize("raw", [b"", b"\xc1", b"\x93\x01\x02", msgpack.packb([1, 2]), b"\x85\xa1v\x01"])
def test_garbage_rejected(raw):
    with pytest.raises(MessageError):
        decode(raw)


def test_truncated_rejected():
    raw = encode(make_frame())
    for n in (1, 10, len(raw) // 2, len(raw) - 1):
        with pytest.raises(MessageError):
            decode(raw[:n])


def test_key_consistency():
    raw = encode(make_frame(drone_id="d1"))
    with pytest.raises(MessageError, match="arrived on the key"):
        decode(raw, drone_id=keys.drone_of(keys.frame("d2")))
    assert decode(raw, drone_id="d1").drone_id == "d1"


def test_expect_type():
    with pytest.raises(MessageError, match="expected a 'status'"):
        decode(encode(make_frame()), Status)


def test_encode_refuses_bad_message():
    with pytest.raises(MessageError):
        encode(make_frame(position_m=(0.0, math.nan, 0.0)))


def test_plan_rejects():
    good = CapturePlan("d1", "p1", 1, 2.0, "gs", (CapturePose((0, 0, 3), 0.0),))
    d = msgpack.unpackb(encode(good), raw=False)
    d["poses"] = []
    with pytest.raises(MessageError, match="non-empty"):
        decode(repack(d))
    d["poses"] = [{"position_m": [0, 0, 1], "yaw_deg": 0, "pitch_deg": 120}]
    with pytest.raises(MessageError, match=r"poses\[0\].*pitch_deg"):
        decode(repack(d))


def test_store_keys():
    k = keys.store_frame("d1", "f1", 42)
    assert k == "flynerf/d1/store/f1/42"
    assert keys.parse_store_key(k) == ("d1", "f1", 42)
    assert keys.parse_store_key(keys.store_index("d1", "f1")) == ("d1", "f1", None)
    with pytest.raises(MessageError):
        keys.parse_store_key("flynerf/d1/store/f1/x")
    with pytest.raises(MessageError):
        keys.frame("bad/id")


def test_codecs():
    rgb = np.random.default_rng(1).integers(0, 255, (40, 50, 3), dtype=np.uint8)
    out = decode_jpeg(encode_jpeg(rgb, quality=100))
    assert out.shape == rgb.shape and np.abs(out.astype(int) - rgb).mean() < 6
    depth = np.random.default_rng(2).uniform(0.2, 60, (30, 20))
    back = decode_depth_png(encode_depth_png(depth))
    assert np.abs(back - depth).max() <= 0.0005 + 1e-6  # mm quantisation
    with pytest.raises(ValueError):
        decode_jpeg(b"\xff\xd8garbage")


def test_a_status_carries_a_drone_state_and_refuses_an_unknown_one():
    from flynerf.shared.messages import Status
    from flynerf.shared.states import DroneState

    s = decode(encode(Status("d1", 1.0, "waiting_plan")))
    assert s.state is DroneState.WAITING_PLAN and s.state == "waiting_plan"
    wire = msgpack.unpackb(encode(Status("d1", 1.0, "idle")))
    raw = msgpack.packb({**wire, "state": "dancing"})
    with pytest.raises(MessageError, match="state: 'dancing' is not a drone state"):
        decode(raw)
    # the link's error count travels; a status without one (an older agent) reads as none
    assert decode(encode(Status("d1", 1.0, "idle", link_errors=3))).link_errors == 3
    assert decode(msgpack.packb({k: v for k, v in wire.items() if k != "link_errors"})).link_errors == 0
    with pytest.raises(MessageError, match="link_errors"):
        decode(msgpack.packb({**wire, "link_errors": -1}))


def test_a_plan_signed_with_int_numbers_verifies_after_the_wire():
    """A station config's ``speed_mps: 2`` (an int) once made every plan a 'bad signature': the
    wire form is canonical (numbers as floats), so what the drone decodes signs the same."""
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

    from flynerf.shared.messages import CapturePlan, CapturePose, decode, encode
    from flynerf.shared.signing import public_key_of, sign_plan, verify_plan

    key = Ed25519PrivateKey.generate()
    plan = sign_plan(CapturePlan("d1", "p1", 1, 100, "ground1", (CapturePose((1, 2, 3), 90, 0),), speed_mps=2), key)
    received = decode(encode(plan), CapturePlan)
    assert verify_plan(received, public_key_of(key)) and received.speed_mps == 2.0
    assert encode(plan) == encode(received)


def test_refusals_quote_what_they_refused_within_bounds():
    """An error quoting a 2,000-character field stays short: a plan's refusal reason goes back
    over the wire within its cap, and a PlanReply cuts any longer reason."""
    import msgpack

    from flynerf.shared.messages import MAX_REASON, MessageError, PlanReply, decode, encode

    raw = msgpack.packb({"v": 1, "type": "t" * 2000}, use_bin_type=True)
    with pytest.raises(MessageError) as e:
        decode(raw)
    assert len(str(e.value)) < 200 and "2002 chars" in str(e.value)
    reply = PlanReply("d1", "", False, "x" * 5000)
    assert len(reply.reason) <= MAX_REASON and decode(encode(reply)).reason == reply.reason
