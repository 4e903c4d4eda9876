import pytest

from flynerf.onboard.store import CaptureStore, StoreFullError


def test_put_get_and_restart(tmp_path):
    s = CaptureStore(tmp_path)
    for i in range(5):
        assert s.next_seq("f1") == i
        s.put("f1", i, b"frame%d" % i)
    # a crash mid-write leaves a temporary file: the next open removes it and ignores it
    (tmp_path / "f1" / ".tmp00000005").write_bytes(b"half")
    s2 = CaptureStore(tmp_path)
    assert s2.seqs("f1") == [0, 1, 2, 3, 4]
    assert s2.next_seq("f1") == 5
    assert s2.get("f1", 3) == b"frame3"
    assert s2.get("f1", 9) is None
    assert not (tmp_path / "f1" / ".tmp00000005").exists()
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
