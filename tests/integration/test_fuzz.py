"""10,000 fuzzed messages on every key, over real Zenoh sessions, malformed and valid-but-wrong
(huge numbers, long strings, truncated JPEGs, frames of another size, unsigned or mis-signed
plans): nothing crashes, each bad frame / status / telemetry is rejected and counted at the
ground's ingest, each plan is answered with a refusal by the drone's real plan gate, and
afterwards a valid frame, a valid signed plan and a store query still work. The seed is
printed (``FLYNERF_FUZZ_SEED`` replays a run)."""

import json
import os
import random

import msgpack
import numpy as np
import pytest
import zenoh
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from flynerf.ground.ingest import Ingest
from flynerf.ground.plansend import make_plan
from flynerf.onboard.camera.base import CapturedImage
from flynerf.onboard.link import DroneLink
from flynerf.onboard.plans import PlanGate, PlanPolicy
from flynerf.onboard.store import CaptureStore
from flynerf.onboard.stream import FrameStreamer
from flynerf.shared import keys
from flynerf.shared.codec import encode_jpeg
from flynerf.shared.messages import (CapturePlan, CapturePose, Frame, Intrinsics, MessageError, PlanReply, Status,
                                     Telemetry, decode, encode)
from flynerf.shared.signing import public_key_of
from flynerf.shared.zconfig import ZenohSettings, open_session

from ..conftest import free_port, wait_for

N = 10_000
SEED = int(os.environ.get("FLYNERF_FUZZ_SEED", random.SystemRandom().randrange(2**32)))
INTR = Intrinsics(32, 24, 30.0, 30.0, 16.0, 12.0)
STATION = Ed25519PrivateKey.generate()
BIG = [2**63 - 1, 2**64 - 1, 2**53, -(2**63), 1e308, -1e308]  #: numbers msgpack carries, none a field takes
LONG = ["x" * 5000, "é" * 2000, "\u00b2" * 100, "a/b/../c", "\x00" * 300]


def _jpeg(w=32, h=24, seed=0):
    return encode_jpeg((np.random.default_rng(seed).random((h, w, 3)) * 255).astype(np.uint8), 80)


def samples():
    frame = Frame("d1", "f1", 0, 1.0, (0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0), INTR, _jpeg())
    return {"frame": encode(frame), "status": encode(Status("d1", 1.0, "survey", "f1", 3, 4)),
            "telemetry": encode(Telemetry("d1", 1.0, (0, 0, 1), (0, 0, 0), (1, 0, 0, 0), 90.0, True, True, "OFFBOARD")),
            "plan": encode(CapturePlan("d1", "p1", 1, 1.0, "ground1", (CapturePose((1.0, 2.0, 3.0), 0.0, 0.0),)))}


def _wrong_frame(rng: random.Random) -> bytes:
    """A frame that decodes as a message and that ingest must still refuse: its JPEG cut short,
    or the size of another camera than the flight's (32x24)."""
    seq = rng.randrange(1, 10_000)
    if rng.random() < 0.5:
        whole = _jpeg(seed=seq)
        body = whole.index(b"\xff\xda") + 16  # the header whole (it decodes as a message), the scan cut
        img, intr = whole[: rng.randrange(body, len(whole) - 2)], INTR
    else:
        intr = Intrinsics(64, 48, 60.0, 60.0, 32.0, 24.0)
        img = _jpeg(64, 48, seq)
    return encode(Frame("d1", "f1", seq, 1.0, (0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0), intr, img))


def mutate(raw: bytes, rng: random.Random) -> bytes:
    """Random bytes, truncations, bit flips, or a valid message with one field replaced (by
    nonsense, a huge number, a long string), a nested field replaced, or a field dropped."""
    kind = rng.randrange(7)
    if kind == 0:
        return rng.randbytes(rng.randrange(0, 200))
    if kind == 1:
        return raw[: rng.randrange(0, len(raw))]
    if kind == 2:
        b = bytearray(raw)
        for _ in range(rng.randrange(1, 8)):
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
        return bytes(b)
    d = msgpack.unpackb(raw, raw=False)
    k = rng.choice(list(d))
    if kind == 3:
        del d[k]
    elif kind == 4 and isinstance(d[k], (dict, list)) and d[k]:
        inner = d[k]
        if isinstance(inner, list):
            inner[rng.randrange(len(inner))] = rng.choice(BIG + LONG + [None, {"a": 1}])
        else:
            inner[rng.choice(list(inner))] = rng.choice(BIG + LONG + [None, []])
    else:
        d[k] = rng.choice([None, -1, float("nan"), float("inf"), b"\x00" * 10, [], {"a": 1}, True, "d2", *BIG, *LONG])
    return msgpack.packb(d, use_bin_type=True)


def test_decode_never_raises_anything_but_message_error():
    rng = random.Random(SEED)
    print("FLYNERF_FUZZ_SEED", SEED)
    for name, raw in samples().items():
        for _ in range(N):
            try:
                decode(mutate(raw, rng))
            except MessageError:
                pass


@pytest.mark.timeout(600)
def test_fuzzed_messages_on_every_key_are_rejected_and_counted(tmp_path):
    print("FLYNERF_FUZZ_SEED", SEED)
    port = free_port()
    rng = random.Random(SEED)
    raw = samples()
    gate = PlanGate(PlanPolicy(station_id="ground1", trusted=(public_key_of(STATION),),
                               geofence_lo=(-20, -20, 0), geofence_hi=(20, 20, 20)))

    def handler(plan):  # the drone's real gate: every check it makes, in its order
        reason = gate.check(plan, start_m=(0.0, 0.0, 0.0))
        if not reason:
            gate.accept(plan)
        return PlanReply("d1", plan.plan_id, not reason, reason or "accepted")

    with open_session(ZenohSettings.loopback(port, listen=True)) as ds, \
            open_session(ZenohSettings.loopback(port, listen=False)) as gs:
        store = CaptureStore(tmp_path / "store")
        link = DroneLink(ds, "d1", store, plan_handler=handler)
        streamer = FrameStreamer(store, link, "d1", "f1", status_period_s=0)
        ing = Ingest(gs, tmp_path / "ground", ("d1",)).start()
        try:
            wait_for(lambda: link.ground_listening(), 10, "the ground's subscriber")
            streamer.capture(CapturedImage(1.0, INTR, rgb=np.zeros((24, 32, 3), np.uint8)), cam2world=np.eye(4))
            wait_for(lambda: ing.stats.written == 1, 10, "the flight's first frame (its size is the flight's)")
            # blocking, as the agent's own publishers are: a burst on a loaded machine is queued, not dropped
            pub = {k: ds.declare_publisher(getattr(keys, k)("d1"), congestion_control=zenoh.CongestionControl.BLOCK)
                   for k in ("frame", "status", "telemetry")}
            bad = wrong = 0
            for k, p in pub.items():
                for i in range(N):
                    if k == "frame" and i % 10 == 0:
                        p.put(_wrong_frame(rng))  # a message that decodes, with an image ingest must refuse
                        wrong += 1
                        continue
                    msg = mutate(raw[k], rng)
                    try:
                        decode(msg, {"frame": Frame, "status": Status, "telemetry": Telemetry}[k], drone_id="d1")
                        continue  # a mutation that is still a valid message: not sent
                    except MessageError:
                        bad += 1
                    p.put(msg)
            wait_for(lambda: ing.stats.rejected >= bad + wrong, 300, f"{bad + wrong} rejections")
            assert ing.stats.rejected == bad + wrong and ing.stats.written == 1, ing.stats.to_dict()
            assert not ing.stats.thread_errors, ing.stats.thread_errors
            # plans: every fuzzed query gets an answer, every one a refusal (unsigned, mis-signed, malformed)
            for i in range(N):
                msg = mutate(raw["plan"], rng)
                replies = [r for r in gs.get(keys.plan("d1"), payload=msg, timeout=5) if r.ok is not None]
                assert len(replies) == 1, f"plan query {i} (seed {SEED}) got no answer"
                assert decode(replies[0].ok.payload.to_bytes()).accepted is False
            assert not link.errors, link.errors
            # and the link still works: a frame, a signed plan, a store query
            streamer.capture(CapturedImage(2.0, INTR, rgb=np.zeros((24, 32, 3), np.uint8)), cam2world=np.eye(4))
            wait_for(lambda: ing.stats.written == 2, 10, "a real frame after the fuzzing")
            good = make_plan("d1", "p9", 10, "ground1", [CapturePose((1.0, 2.0, 3.0), 0.0, 0.0)], 2.0, key=STATION)
            replies = [r for r in gs.get(keys.plan("d1"), payload=encode(good), timeout=5) if r.ok is not None]
            assert decode(replies[0].ok.payload.to_bytes()).accepted, "a valid signed plan after the fuzzing"
            replies = [r for r in gs.get(keys.store_frame("d1", "f1", 1), timeout=5) if r.ok is not None]
            assert decode(replies[0].ok.payload.to_bytes(), Frame).seq == 1
            print("FAULT", json.dumps({"test": "fuzzed messages", "seed": SEED, "per_key": N, "invalid_sent": bad,
                                       "valid_but_wrong_frames": wrong, "rejected_counted": ing.stats.rejected,
                                       "written": 2, "plan_queries": N, "plans_refused": N,
                                       "top_reasons": dict(ing.stats.rejected_by_reason.most_common(5))}))
        finally:
            ing.stop()
            streamer.close()
            link.close()
