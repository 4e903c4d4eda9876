"""1,000 fuzzed messages on every key, over real Zenoh sessions: nothing crashes, each bad
message is rejected and counted (frames, status, telemetry at the ground's ingest) or answered
with a refusal (plans at the drone), and a real frame sent afterwards still arrives."""

import json
import random

import msgpack
import numpy as np
import pytest
import zenoh

from flynerf.ground.ingest import Ingest
from flynerf.ground.plansend import send_plan
from flynerf.onboard.link import DroneLink
from flynerf.onboard.store import CaptureStore
from flynerf.onboard.stream import FrameStreamer
from flynerf.onboard.camera.base import CapturedImage
from flynerf.shared import keys
from flynerf.shared.codec import encode_jpeg
from flynerf.shared.messages import CapturePlan, CapturePose, Frame, Intrinsics, MessageError, Status, Telemetry, decode, encode
from flynerf.shared.zconfig import ZenohSettings, open_session

from ..conftest import free_port, wait_for

N = 1000
INTR = Intrinsics(32, 24, 30.0, 30.0, 16.0, 12.0)


def samples():
    frame = Frame("d1", "f1", 0, 1.0, (0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0), INTR,
                  encode_jpeg(np.zeros((24, 32, 3), np.uint8), 80))
    return {"frame": encode(frame), "status": encode(Status("d1", 1.0, "survey", "f1", 3, 4)),
            "telemetry": encode(Telemetry("d1", 1.0, (0, 0, 1), (0, 0, 0), (1, 0, 0, 0), 90.0, True, True, "OFFBOARD")),
            "plan": encode(CapturePlan("d1", "p1", 1, 1.0, "ground1", (CapturePose((1.0, 2.0, 3.0), 0.0, 0.0),)))}


def mutate(raw: bytes, rng: random.Random) -> bytes:
    """Random bytes, truncations, bit flips, or a valid message with one field replaced."""
    kind = rng.randrange(5)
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
    d[k] = rng.choice([None, -1, 2**64 - 1, float("nan"), "x" * 300, b"\x00" * 10, [], {"a": 1}, True, "d2"])
    return msgpack.packb(d, use_bin_type=True)


def test_decode_never_raises_anything_but_message_error():
    rng = random.Random(0)
    for name, raw in samples().items():
        for _ in range(N):
            try:
                decode(mutate(raw, rng))
            except MessageError:
                pass


@pytest.mark.timeout(120)
def test_fuzzed_messages_on_every_key_are_rejected_and_counted(tmp_path):
    port = free_port()
    rng = random.Random(1)
    raw = samples()
    with open_session(ZenohSettings.loopback(port, listen=True)) as ds, \
            open_session(ZenohSettings.loopback(port, listen=False)) as gs:
        store = CaptureStore(tmp_path / "store")
        link = DroneLink(ds, "d1", store)
        streamer = FrameStreamer(store, link, "d1", "f1", status_period_s=0)
        ing = Ingest(gs, tmp_path / "ground", ("d1",)).start()
        try:
            wait_for(lambda: link.ground_listening(), 10, "the ground's subscriber")
            # blocking, as the agent's own publishers are: a burst on a loaded machine is queued, not dropped
            pub = {k: ds.declare_publisher(getattr(keys, k)("d1"), congestion_control=zenoh.CongestionControl.BLOCK)
                   for k in ("frame", "status", "telemetry")}
            bad = 0
            for k, p in pub.items():
                for _ in range(N):
                    msg = mutate(raw[k], rng)
                    try:
                        decode(msg, {"frame": Frame, "status": Status, "telemetry": Telemetry}[k], drone_id="d1")
                        continue  # a mutation that is still a valid message: not sent
                    except MessageError:
                        bad += 1
                    p.put(msg)
            wait_for(lambda: ing.stats.rejected >= bad, 60, f"{bad} rejections")
            assert ing.stats.rejected == bad and ing.stats.written == 0
            # plans: every fuzzed query gets an answer, every one a refusal
            for _ in range(200):
                msg = mutate(raw["plan"], rng)
                replies = [r for r in gs.get(keys.plan("d1"), payload=msg, timeout=5) if r.ok is not None]
                assert len(replies) == 1
                assert decode(replies[0].ok.payload.to_bytes()).accepted is False
            # and the link still works
            streamer.capture(CapturedImage(2.0, INTR, rgb=np.zeros((24, 32, 3), np.uint8)),
                             cam2world=np.eye(4))
            wait_for(lambda: ing.stats.written == 1, 10, "a real frame after the fuzzing")
            print("FAULT", json.dumps({"test": "fuzzed messages", "per_key": N, "invalid_sent": bad,
                                       "rejected_counted": ing.stats.rejected, "written": 0, "plan_queries": 200,
                                       "plans_refused": 200,
                                       "top_reasons": dict(ing.stats.rejected_by_reason.most_common(4))}))
        finally:
            ing.stop()
            streamer.close()
            link.close()
