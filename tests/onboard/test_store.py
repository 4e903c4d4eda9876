import os
import subprocess
import sys

import pytest

from flynerf.onboard.store import CaptureStore, StoreFullError


def test_put_get_and_restart(tmp_path):
    s = CaptureStore(tmp_path)
    for i in range(5):
        assert s.next_seq("f1") == i
        s.put("f1", i, b"frame%d" % i)
    # a crash mid-write leaves a temporary file: the next open removes it and ignores it
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    (tmp_path / "f1" / f".tmp00000005-{int(dead.stdout)}").write_bytes(b"half")
    # ... but a write still in progress (a live process's) is left alone
    (tmp_path / "f1" / f".tmp00000006-{os.getpid()}").write_bytes(b"being written")
    s2 = CaptureStore(tmp_path)
    assert s2.seqs("f1") == [0, 1, 2, 3, 4]
    assert s2.next_seq("f1") == 5
    assert s2.get("f1", 3) == b"frame3"
    assert s2.get("f1", 9) is None
    assert [f.name for f in (tmp_path / "f1").glob(".tmp*")] == [f".tmp00000006-{os.getpid()}"]
    assert s2.used_bytes == sum(len(b"frame%d" % i) for i in range(5))


def test_refuses_overwrite(tmp_path):
    s = CaptureStore(tmp_path)
    s.put("f1", 0, b"a")
    with pytest.raises(FileExistsError):
        s.put("f1", 0, b"b")
    assert s.get("f1", 0) == b"a"


def test_quota(tmp_path):
    s = CaptureStore(tmp_path, quota_bytes=25)
    s.put("f1", 0, b"x" * 10)
    s.put("f1", 1, b"x" * 10)
    with pytest.raises(StoreFullError, match="quota of 25 bytes is full"):
        s.put("f1", 2, b"x" * 10)
    assert s.seqs("f1") == [0, 1]
    assert s.get("f1", 1) == b"x" * 10
    assert not list((tmp_path / "f1").glob(".tmp*"))


def test_bad_flight_id(tmp_path):
    with pytest.raises(ValueError, match="may only use"):
        CaptureStore(tmp_path).put("../x", 0, b"a")
