"""The stage runner: each stage's record written last, a rerun skipping what is done.

A stage is a name and a function returning a JSON-able dict (what it did). The runner writes
that dict to ``stages/<name>.json`` after the stage's own files, so a record on disk means
its outputs are complete; a rerun loads the record instead of running the stage (delete it
to redo the stage). A stop request ends the mission at the next stage boundary; stages that
use this machine's CPU/GPU hold the compute lock, so a station serving several drones trains
one NeRF at a time.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from flynerf.shared.files import write_json

__all__ = ["MissionError", "MissionStopped", "StageRecord", "StageRunner"]


class MissionError(RuntimeError):
    pass


class MissionStopped(MissionError):
    """The mission was asked to stop; every finished stage is on disk and a rerun goes on."""


@dataclass(frozen=True)
class StageRecord:
    """What one finished stage did (its own keys, and ``stage_s``); ``stages/<name>.json``."""

    name: str
    values: dict

    FOLDER = "stages"

    def save(self, root: Path) -> Path:
        return write_json(Path(root) / self.FOLDER / f"{self.name}.json", self.values)

    @classmethod
    def load(cls, root: Path, name: str) -> "StageRecord | None":
        path = Path(root) / cls.FOLDER / f"{name}.json"
        return cls(name, json.loads(path.read_text())) if path.is_file() else None


class StageRunner:
    def __init__(self, out: Path, say: Callable[[str], None] = print, stop: threading.Event | None = None,
                 compute_lock=None, on_done: Callable[[str], None] | None = None):
        """``on_done(name)`` is called after each stage, run or skipped (the live view)."""
        self.out = Path(out)
        self.say = say
        self.stop = stop or threading.Event()
        self.compute_lock = compute_lock
        self.on_done = on_done
        self.current: str | None = None  #: the stage running now (None between stages)
        self.records: dict[str, dict] = {}
        (self.out / StageRecord.FOLDER).mkdir(parents=True, exist_ok=True)

    def __call__(self, name: str, fn: Callable[[], dict], *, drone: bool = False, checkpoints: bool = False) -> dict:
        """Run stage ``name`` unless its record is on disk. ``drone``: it waits on the drone,
        not on this machine (no compute lock); ``checkpoints``: a stop during it leaves a
        checkpoint that a rerun resumes, and no record."""
        done = StageRecord.load(self.out, name)
        if done is not None:
            self.records[name] = done.values
            self.say(f"[{name}] done before, skipped")
            self._done(name)
            return done.values
        if self.stop.is_set():
            raise MissionStopped(f"stopped before {name}")
        self.say(f"[{name}] ...")
        self.current = name
        t = time.perf_counter()
        lock = self.compute_lock if self.compute_lock is not None and not drone else contextlib.nullcontext()
        try:
            with lock:
                result = fn()
        finally:
            self.current = None
        if self.stop.is_set() and checkpoints:
            raise MissionStopped(f"stopped during {name} (its checkpoint is kept; a rerun resumes it)")
        result = {**result, "stage_s": round(time.perf_counter() - t, 1)}
        StageRecord(name, result).save(self.out)
        self.records[name] = result
        self.say(f"[{name}] done in {result['stage_s']:.0f} s")
        self._done(name)
        return result

    def _done(self, name: str) -> None:
        if self.on_done is not None:
            self.on_done(name)
