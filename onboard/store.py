"""The capture store: every frame on the drone's disk before it is sent, keyed by (flight, seq).

Layout: ``ROOT/<flight_id>/<seq:08d>.msgpack`` holds the exact encoded :class:`Frame` message
that was (or will be) published, so a re-send is byte-identical. Writes are atomic (temporary
file, fsync, rename); the temporary file is named after the writing process, and opening the
store removes only those whose process is gone (a crash's half-written leftovers), never one
that a live writer is still filling — any process may open the store to read it while the agent
writes. The index is rebuilt from the files, so the store survives restarts. A disk quota, and the disk
really filling up, both refuse the write with :class:`StoreFullError` and leave what is stored
untouched.
"""

from __future__ import annotations

import errno
import os
import threading
from pathlib import Path

from flynerf.shared.messages import check_id

__all__ = ["CaptureStore", "StoreFullError"]

_SUFFIX = ".msgpack"


class StoreFullError(OSError):
    """The store's quota or the disk is full; nothing was written."""


def _writer_alive(tmp_name: str) -> bool:
    """Whether the process that named this temporary file (``.tmpSEQ-PID``) still runs."""
    pid = tmp_name.rpartition("-")[2]
    if not pid.isdigit():
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, someone else's
        return True
    return True


class CaptureStore:
    """Frames on disk, keyed by (flight_id, seq); safe to use from several threads."""

    def __init__(self, root: str | os.PathLike, quota_bytes: int | None = None, fsync: bool = True):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.quota_bytes = quota_bytes
        self.fsync = fsync
        self._lock = threading.Lock()
        self._index: dict[str, dict[int, int]] = {}  # flight -> seq -> size
        self.used_bytes = 0
        self._scan()

    def _scan(self) -> None:
        for flight_dir in sorted(p for p in self.root.iterdir() if p.is_dir()):
            seqs: dict[int, int] = {}
            for f in flight_dir.iterdir():
                if f.name.startswith(".tmp"):
                    if not _writer_alive(f.name):
                        f.unlink(missing_ok=True)  # a write that a crash interrupted
                elif f.suffix == _SUFFIX and f.stem.isdigit():
                    size = f.stat().st_size
                    seqs[int(f.stem)] = size
                    self.used_bytes += size
            self._index[flight_dir.name] = seqs

    def _path(self, flight_id: str, seq: int) -> Path:
        return self.root / check_id(flight_id, "flight_id") / f"{seq:08d}{_SUFFIX}"

    def put(self, flight_id: str, seq: int, data: bytes) -> Path:
        """Write one encoded frame atomically; refuses to overwrite a stored one."""
        path = self._path(flight_id, seq)
        with self._lock:
            if seq in self._index.get(flight_id, {}):
                raise FileExistsError(f"frame {flight_id}/{seq} is already stored")
            if self.quota_bytes is not None and self.used_bytes + len(data) > self.quota_bytes:
                raise StoreFullError(
                    errno.ENOSPC,
                    f"capture store quota of {self.quota_bytes} bytes is full "
                    f"({self.used_bytes} used, frame needs {len(data)})",
                )
            path.parent.mkdir(exist_ok=True)
            tmp = path.parent / f".tmp{seq:08d}-{os.getpid()}"
            try:
                with open(tmp, "wb") as f:
                    f.write(data)
                    if self.fsync:
                        f.flush()
                        os.fsync(f.fileno())
                os.replace(tmp, path)
            except OSError as e:
                tmp.unlink(missing_ok=True)
                if e.errno in (errno.ENOSPC, errno.EDQUOT):
                    raise StoreFullError(e.errno, f"disk full while storing frame {flight_id}/{seq}: {e}") from e
                raise
            self._index.setdefault(flight_id, {})[seq] = len(data)
            self.used_bytes += len(data)
        return path

    def get(self, flight_id: str, seq: int) -> bytes | None:
        """The stored bytes of one frame, or None if the store does not hold it."""
        with self._lock:
            if seq not in self._index.get(flight_id, {}):
                return None
        return self._path(flight_id, seq).read_bytes()

    def seqs(self, flight_id: str) -> list[int]:
        with self._lock:
            return sorted(self._index.get(flight_id, {}))

    def next_seq(self, flight_id: str) -> int:
        """The sequence number the next frame of this flight gets (continues after a restart)."""
        with self._lock:
            seqs = self._index.get(flight_id)
            return max(seqs) + 1 if seqs else 0

    def flights(self) -> list[str]:
        with self._lock:
            return sorted(self._index)

    def count(self, flight_id: str | None = None) -> int:
        with self._lock:
            if flight_id is not None:
                return len(self._index.get(flight_id, {}))
            return sum(len(v) for v in self._index.values())
