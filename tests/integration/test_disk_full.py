"""Fault: the drone's disk fills mid-stream: capture stops with a clear status that reaches the
ground, and every frame stored before is intact and in the ground's dataset."""

import json

import pytest

from flynerf.ground.ingest import Ingest
from flynerf.onboard.store import CaptureStore
from flynerf.shared.messages import Frame, decode
from flynerf.shared.zconfig import ZenohSettings, open_session

from ..conftest import free_port, wait_for
from .test_stream import onboard_args


@pytest.mark.timeout(120)
def test_store_full_stops_capture_with_a_clear_status(procs, tmp_path):
    port = free_port()
    store_dir, out = tmp_path / "store", tmp_path / "ground"
    with open_session(ZenohSettings.loopback(port, listen=False)) as s, Ingest(s, out, ("drone1",)) as ing:
        drone = procs.flynerf(*onboard_args(store_dir, port, 200, 20, "--quota-mb", "0.3", "--wait-ground", "15",
                                            "--linger", "5"), name="drone")
        wait_for(lambda: (st := ing.statuses.get("drone1")) is not None and st.state == "store_full", 60,
                 "the store_full status")
        assert drone.wait(timeout=30) == 1
        log = drone.log_path.read_text()
        assert "capture stopped" in log and "quota" in log
        store = CaptureStore(store_dir)
        n = store.count("f1")
        assert 0 < n < 200
        wait_for(lambda: ing.frames("drone1", "f1") == n and not ing.missing(), 20, "every stored frame on the ground")
    for seq in store.seqs("f1"):
        frame = decode(store.get("f1", seq), Frame)  # intact
        img = out / "drone1" / "f1" / "images" / f"frame_{frame.seq:06d}.jpg"
        assert img.read_bytes() == frame.image
    assert json.loads((out / "drone1" / "f1" / "transforms.json").read_text())["frames"][-1]["seq"] == n - 1
    print("FAULT", json.dumps({"test": "disk full onboard", "frames_offered": 200, "stored": n, "received": n,
                               "corrupted": 0, "status": "store_full"}))
