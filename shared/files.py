"""Files written so that a reader (or a crash) sees the old content or the new, never half."""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path

__all__ = ["atomic_write", "write_json"]


def atomic_write(path: str | Path, data: bytes | str, fsync: bool = True) -> None:
    """Write ``data`` (bytes, or text as UTF-8) to ``path`` through a temporary file beside it,
    one of this process and thread's own: two writers of one file never share a temporary."""
    path = Path(path)
    tmp = path.with_name(f".tmp.{os.getpid()}.{threading.get_ident()}.{path.name}")
    try:
        with open(tmp, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
            if fsync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:  # a full disk: the half-written temporary would hold the space it lacked
        tmp.unlink(missing_ok=True)
        raise


def write_json(path: str | Path, body) -> Path:
    """``body`` as indented JSON at ``path`` (its folder made), atomically but without fsync:
    the mission's artifacts, which a rerun can make again."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, json.dumps(body, indent=1), fsync=False)
    return path
