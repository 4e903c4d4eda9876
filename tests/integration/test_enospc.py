"""Fault: a real full disk (ENOSPC from a small tmpfs, not a quota), on the drone's store and on
the ground's dataset. The drone stops capturing with a clear status and keeps every frame it
stored; the ground writes nothing half, and once space is back every frame arrives intact."""

import json
import shutil
import subprocess

import pytest

from flynerf.ground.ingest import Ingest
from flynerf.onboard.store import CaptureStore
from flynerf.shared.messages import Frame, decode
from flynerf.shared.zconfig import ZenohSettings, open_session

from ..conftest import free_port, wait_for
from .test_stream import assert_identical, onboard_args


@pytest.fixture
def small_fs(tmp_path):
    """``mount(name, kib)``: a folder under tmp_path that is a tmpfs of ``kib`` KiB (unmounted after)."""
    mounted = []

    def mount(name, kib):
        d = tmp_path / name
        d.mkdir()
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={kib}k", "tmpfs", str(d)], capture_output=True, text=True)
        if r.returncode != 0:
            pytest.skip(f"a small filesystem needs mount (root or CAP_SYS_ADMIN): {r.stderr.strip()}")
        mounted.append(d)
        return d

    yield mount
    for d in mounted:
        subprocess.run(["umount", "-l", str(d)], capture_output=True)


def _leftovers(root):
    return [p for p in root.rglob("*") if p.name.startswith(".tmp")]


@pytest.mark.timeout(120)
def test_the_drone_store_on_a_full_disk_stops_capture_and_keeps_what_it_stored(procs, tmp_path, small_fs):
    store_dir, out = small_fs("store", 256), tmp_path / "ground"
    port = free_port()
    with open_session(ZenohSettings.loopback(port, listen=False)) as s, Ingest(s, out, ("drone1",)) as ing:
        drone = procs.flynerf(*onboard_args(store_dir, port, 400, 20, "--wait-ground", "15", "--linger", "5"),
                              name="drone")
        wait_for(lambda: (st := ing.statuses.get("drone1")) is not None and st.state == "store_full", 60,
                 "the store_full status")
        assert drone.wait(timeout=30) == 1
        log = drone.log_path.read_text()
        assert "capture stopped" in log and "disk full while storing frame" in log, log[-2000:]
        store = CaptureStore(store_dir)
        n = store.count("f1")
        assert 0 < n < 400 and _leftovers(store_dir) == []  # the half-written frame was removed
        wait_for(lambda: ing.frames("drone1", "f1") == n and not ing.missing(), 20, "every stored frame on the ground")
        for seq in store.seqs("f1"):
            frame = decode(store.get("f1", seq), Frame)  # intact
            assert (out / "drone1" / "f1" / "images" / f"frame_{frame.seq:06d}.jpg").read_bytes() == frame.image
    print("FAULT", json.dumps({"test": "ENOSPC on the drone's store", "frames_offered": 400, "stored": n,
                               "received": n, "leftover_temporaries": 0, "status": "store_full"}))


@pytest.mark.timeout(150)
def test_a_full_ground_disk_writes_nothing_half_and_every_frame_arrives_once_space_is_back(procs, tmp_path, small_fs):
    out = small_fs("ground", 8192)
    filler = out / "filler"
    with open(filler, "wb") as f:  # leave room for a few frames only
        f.write(bytes(shutil.disk_usage(out).free - 160 * 1024))
    store, port, n = tmp_path / "store", free_port(), 40
    procs.flynerf(*onboard_args(store, port, n, 10, "--wait-ground", "15", "--linger", "90"), name="drone")
    with open_session(ZenohSettings.loopback(port, listen=False)) as s, Ingest(s, out, ("drone1",)) as ing:
        wait_for(lambda: CaptureStore(store).count("f1") == n, 60, "the drone to store every frame")
        wait_for(lambda: sum(ing.stats.thread_errors.values()) > 0, 20, "the ground's disk to be full")
        stuck = ing.frames("drone1", "f1")
        assert stuck < n and ing.missing(), "the disk never filled: the test proves nothing"
        tj = out / "drone1" / "f1" / "transforms.json"
        if tj.is_file():  # whatever is on disk is whole: every listed frame has its whole image
            for fr in json.loads(tj.read_text())["frames"]:
                assert (out / "drone1" / "f1" / fr["file_path"]).stat().st_size > 0
        assert _leftovers(out) == []  # no temporary holds the space it failed to fill
        errors = dict(ing.stats.thread_errors)
        filler.unlink()  # space is back: what failed is fetched again from the drone's store
        wait_for(lambda: ing.frames("drone1", "f1") == n and not ing.missing(), 60, "every frame once space is back")
        ing.flush()
    assert_identical(store, out, n)
    assert ing.stats.written == n and _leftovers(out) == []
    print("FAULT", json.dumps({"test": "ENOSPC on the ground's dataset", "frames": n, "written_before_full": stuck,
                               "errors_caught": errors, "after_space_back": n, "corrupted": 0}))
