"""Onboard and ground as separate processes on loopback, talking over real Zenoh sessions."""

from __future__ import annotations

import json
import math
import signal
import time
from pathlib import Path

import msgpack
import zenoh

from flynerf.shared import keys
from flynerf.shared.messages import Frame, decode
from flynerf.shared.zconfig import ZenohSettings

from ..conftest import free_port, wait_for


def onboard_args(store: Path, port: int, frames: int, rate: float, *extra: str) -> list[str]:
    return ["onboard", "stream", "--drone", "drone1", "--flight", "f1", "--store", str(store),
            "--frames", str(frames), "--rate", str(rate), "--size", "320x240",
            "--listen", f"tcp/127.0.0.1:{port}", "--no-multicast-scouting", *extra]


def ground_args(out: Path, port: int, *extra: str) -> list[str]:
    return ["ground", "ingest", "--out", str(out), "--connect", f"tcp/127.0.0.1:{port}",
            "--no-multicast-scouting", *extra]


def on_disk(out: Path) -> int:
    meta = out / "drone1" / "f1" / "meta"
    return len([p for p in meta.glob("*.json") if not p.name.startswith(".")]) if meta.is_dir() else 0


def assert_identical(store: Path, out: Path, n: int) -> None:
    """Every stored frame is in the dataset once, with the very same JPEG bytes."""
    body = json.loads((out / "drone1" / "f1" / "transforms.json").read_text())
    seqs = [f["seq"] for f in body["frames"]]
    assert seqs == list(range(n))
    merged = json.loads((out / "transforms.json").read_text())
    assert len(merged["frames"]) == n
    stored = sorted((store / "f1").glob("*.msgpack"))
    assert len(stored) == n
    for p in stored:
        frame = decode(p.read_bytes(), Frame)
        img = out / "drone1" / "f1" / "images" / f"frame_{frame.seq:06d}.jpg"
        assert img.read_bytes() == frame.image


def test_frames_sent_equal_frames_stored_equal_dataset(procs, tmp_path):
    port_d, port_g = free_port(), free_port()
    store, out, n = tmp_path / "store", tmp_path / "ground", 40
    ground = procs.flynerf(*ground_args(out, port_d, "--listen", f"tcp/127.0.0.1:{port_g}",
                                        "--until-frames", str(n), "--timeout", "60"), name="ground")
    drone = procs.flynerf(*onboard_args(store, port_d, n, 10, "--skip", "0,5,17,39", "--wait-ground", "10",
                                        "--linger", "30"), name="drone")
    # a third peer injects bad messages on the frame key while the stream runs
    with zenoh.open(ZenohSettings.loopback(port_g, listen=False).to_config()) as s:
        wait_for(lambda: on_disk(out) >= 5, 30, "the first frames")
        good = msgpack.unpackb((store / "f1" / "00000001.msgpack").read_bytes(), raw=False)
        nan_pose = {**good, "position_m": [0.0, math.nan, 1.0]}
        bad = [
            b"\x00garbage",
            (store / "f1" / "00000001.msgpack").read_bytes()[:1000],  # truncated
            msgpack.packb({**good, "v": 99}, use_bin_type=True),  # wrong version
            msgpack.packb(nan_pose, use_bin_type=True),
            msgpack.packb({**good, "image": b"\xff\xd8" + bytes(25 * 2**20)}, use_bin_type=True),  # oversized
        ]
        pub = s.declare_publisher(keys.frame("drone1"), congestion_control=zenoh.CongestionControl.BLOCK)
        other = s.declare_publisher(keys.frame("drone2"), congestion_control=zenoh.CongestionControl.BLOCK)
        # (a put before the ground's subscription has reached this peer goes nowhere)
        wait_for(lambda: pub.matching_status.matching and other.matching_status.matching, 20, "the ground's subscriber")
        for raw in bad:
            pub.put(raw)
        # a frame of drone1 published on drone2's key is refused too (ground follows all drones)
        other.put((store / "f1" / "00000002.msgpack").read_bytes())
        assert ground.wait(timeout=60) == 0, ground.log_path.read_text()
    stats = json.loads((out / "ingest_stats.json").read_text())
    assert stats["rejected"] == len(bad) + 1, stats
    assert stats["fetched"] >= 4, stats  # the skipped ones came through the queryable
    assert stats["written"] == n
    assert_identical(store, out, n)
    drone.send_signal(signal.SIGTERM)
    assert drone.wait(timeout=20) == 0


def test_ground_killed_mid_stream_loses_nothing(procs, tmp_path):
    port = free_port()
    store, out, n = tmp_path / "store", tmp_path / "ground", 60
    g1 = procs.flynerf(*ground_args(out, port), name="ground1")
    drone = procs.flynerf(*onboard_args(store, port, n, 15, "--wait-ground", "10", "--linger", "60"), name="drone")
    wait_for(lambda: on_disk(out) >= 10, 30, "ground to write 10 frames")
    g1.send_signal(signal.SIGKILL)
    g1.wait(timeout=10)
    killed_at = on_disk(out)
    assert killed_at < n, "the stream ended before the kill: the test proves nothing"
    time.sleep(1.0)
    g2 = procs.flynerf(*ground_args(out, port, "--until-frames", str(n), "--timeout", "60"), name="ground2")
    assert g2.wait(timeout=90) == 0, g2.log_path.read_text()
    assert_identical(store, out, n)
    stats = json.loads((out / "ingest_stats.json").read_text())
    assert stats["written"] == n - killed_at, stats  # the restart wrote only what was missing
    drone.send_signal(signal.SIGTERM)
    drone.wait(timeout=20)


def test_one_ground_station_many_drones(procs, tmp_path):
    ports = [free_port(), free_port()]
    out, n = tmp_path / "ground", 15
    ground = procs.flynerf("ground", "ingest", "--out", str(out), "--no-multicast-scouting",
                           *[x for p in ports for x in ("--connect", f"tcp/127.0.0.1:{p}")],
                           "--until-frames", str(2 * n), "--timeout", "60", name="ground")
    for drone, p in zip(("dA", "dB"), ports):
        procs.flynerf("onboard", "stream", "--drone", drone, "--flight", "f1", "--store", str(tmp_path / drone),
                      "--frames", str(n), "--rate", "20", "--size", "160x120", "--listen", f"tcp/127.0.0.1:{p}",
                      "--no-multicast-scouting", "--wait-ground", "10", "--linger", "30", name=drone)
    assert ground.wait(timeout=60) == 0, ground.log_path.read_text()
    merged = json.loads((out / "transforms.json").read_text())
    assert sorted((f["drone_id"], f["seq"]) for f in merged["frames"]) == sorted(
        (d, s) for d in ("dA", "dB") for s in range(n))
