"""The ground station's ingest: Zenoh frames from one or many drones -> datasets on disk.

Samples are handed from Zenoh's callbacks to a bounded queue (a full queue pushes back on the
drone's blocking publisher rather than dropping) and processed on a worker thread: decode and
validate, de-duplicate by (drone, flight, seq), write. A housekeeping thread notices gaps —
sequence numbers below the highest seen or below the ``last_seq`` a drone's Status reports —
and fetches the missing frames through the drone's store queryable, and regenerates the
``transforms.json`` files. Bad messages are rejected, counted by reason, and the stream goes on.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import zenoh

from flynerf.shared import keys
from flynerf.shared.codec import decode_jpeg
from flynerf.shared.messages import Frame, MessageError, Status, Telemetry, decode

from .dataset import FlightDataset, atomic_write, write_merged

__all__ = ["Ingest", "IngestStats"]

log = logging.getLogger(__name__)


@dataclass
class IngestStats:
    received: int = 0
    written: int = 0
    duplicates: int = 0
    fetched: int = 0
    fetch_failures: int = 0
    rejected: int = 0
    rejected_by_reason: Counter = field(default_factory=Counter)
    last_reasons: deque = field(default_factory=lambda: deque(maxlen=20))
    thread_errors: Counter = field(default_factory=Counter)  #: failures a thread caught and outlived, by thread and kind

    def to_dict(self) -> dict:
        return {
            "received": self.received,
            "written": self.written,
            "duplicates": self.duplicates,
            "fetched": self.fetched,
            "fetch_failures": self.fetch_failures,
            "rejected": self.rejected,
            "rejected_by_reason": dict(self.rejected_by_reason),
            "last_reasons": list(self.last_reasons),
            "thread_errors": dict(self.thread_errors),
        }


#: gaps looked for at once in one flight (:meth:`Ingest.missing`)
GAP_WINDOW = 1024


def _gaps(have: list[int], hi: int, limit: int) -> list[int]:
    """The lowest ``limit`` numbers in [0, hi] not in sorted ``have``."""
    out: list[int] = []
    nxt = 0
    for s in have + [hi + 1]:
        if s > nxt:
            out.extend(range(nxt, min(s, nxt + limit - len(out))))
            if len(out) >= limit:
                break
        nxt = max(nxt, s + 1)
    return out


def _check_image(frame: Frame, size: tuple[int, int] | None) -> None:
    """A frame's image must decode whole (its header, which agrees with the intrinsics, was
    checked on decode) and be the size of its flight's others: one that is not is refused
    before anything is written."""
    w, h = frame.intrinsics.width, frame.intrinsics.height
    if size is not None and (w, h) != size:
        raise MessageError(f"image is {w}x{h}, this flight's frames are {size[0]}x{size[1]}")
    try:
        decode_jpeg(frame.image)
    except ValueError as e:
        raise MessageError(f"image does not decode: {e}") from None


def _reason_class(err: str) -> str:
    """A short, stable bucket for a rejection reason (the full text goes to last_reasons)."""
    for marker in ("not a msgpack", "schema version", "unknown message type", "over the cap",
                   "not JPEG", "not unit", "must be finite", "arrived on the key", "expected a",
                   "does not decode", "this flight's frames are"):
        if marker in err:
            return marker
    return err.split(":")[0][:60]


@dataclass
class _FlightState:
    dataset: FlightDataset
    announced_last: int = -1  # from Status
    missing_since: dict = field(default_factory=dict)  # seq -> first noticed (monotonic)
    next_try: dict = field(default_factory=dict)  # seq -> monotonic time of next fetch


class Ingest:
    """Subscribes to ``drones`` (ids or ``"*"``), writes datasets under ``root``."""

    def __init__(self, session: zenoh.Session, root: str | Path, drones: tuple[str, ...] = ("*",),
                 gap_grace_s: float = 0.3, fetch_timeout_s: float = 2.0, fsync: bool = True,
                 queue_size: int = 256, on_frame: Callable[[Frame, float], None] | None = None):
        self.session = session
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.drones = tuple(drones)
        self.gap_grace_s = gap_grace_s
        self.fetch_timeout_s = fetch_timeout_s
        self.fsync = fsync
        self.on_frame = on_frame
        self.stats = IngestStats()
        self.statuses: dict[str, Status] = {}  #: the latest Status of each drone
        self.telemetry: dict[str, Telemetry] = {}  #: the latest Telemetry of each drone
        self._q: queue.Queue = queue.Queue(maxsize=queue_size)
        self._flights: dict[tuple[str, str], _FlightState] = {}
        self._lock = threading.Lock()
        self._flush_lock = threading.Lock()
        self._stop = threading.Event()
        self._merged_stale = False  #: the merged transforms.json lags the flights' (a write failed)
        self._decls = []
        self._threads = []
        self._resume()

    # -- lifecycle

    def _resume(self) -> None:
        """Pick up every flight already on disk (a restarted ingest)."""
        for drone_dir in sorted(p for p in self.root.iterdir() if p.is_dir()):
            for flight_dir in sorted(p for p in drone_dir.iterdir() if (p / "meta").is_dir()):
                try:
                    self._flight(drone_dir.name, flight_dir.name)
                except MessageError:
                    log.warning("ignoring %s: not a drone/flight folder", flight_dir)

    def start(self) -> "Ingest":
        for d in self.drones:
            self._decls.append(self.session.declare_subscriber(keys.frame(d), self._on_sample("frame")))
            self._decls.append(self.session.declare_subscriber(keys.status(d), self._on_sample("status")))
            self._decls.append(self.session.declare_subscriber(keys.telemetry(d), self._on_telemetry))
        self._threads = [
            threading.Thread(target=self._work, name="ingest-worker", daemon=True),
            threading.Thread(target=self._housekeep, name="ingest-housekeeping", daemon=True),
        ]
        for t in self._threads:
            t.start()
        return self

    def stop(self) -> None:
        for decl in self._decls:
            try:
                decl.undeclare()
            except zenoh.ZError:
                pass
        self._q.put(None)
        self._threads[0].join(timeout=10)
        self._stop.set()
        self._threads[1].join(timeout=10)
        try:
            self.flush()
        except OSError as e:  # every frame and its meta are on disk already; the files are rebuilt on the next start
            log.error("ingest: the last flush failed: %s", e)

    def __enter__(self) -> "Ingest":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- receiving

    def _on_sample(self, kind: str):
        def callback(sample: zenoh.Sample) -> None:
            self._q.put((kind, str(sample.key_expr), sample.payload.to_bytes()))

        return callback

    def _on_telemetry(self, sample: zenoh.Sample) -> None:
        # tiny and latest-wins: decoded here, not queued behind frames
        key = str(sample.key_expr)
        try:
            t = decode(sample.payload.to_bytes(), Telemetry, drone_id=keys.drone_of(key))
        except MessageError as e:
            self._reject(key, str(e))
            return
        except Exception as e:  # in Zenoh's callback thread: nothing may escape it
            self._reject(key, f"{type(e).__name__}: {e}")
            return
        self.telemetry[t.drone_id] = t

    def _work(self) -> None:
        while (item := self._q.get()) is not None:
            kind, key, raw = item
            try:
                if kind == "frame":
                    self._handle_frame(key, raw, fetched=False)
                else:
                    self._handle_status(key, raw)
            except MessageError as e:
                self._reject(key, str(e))
            except Exception as e:  # a full disk, a bug: ingest goes on; the frame is fetched again later
                with self._lock:
                    self.stats.thread_errors[f"worker: {type(e).__name__}"] += 1
                log.exception("failed to ingest a sample on %s", key)

    def _reject(self, key: str, reason: str) -> None:
        with self._lock:
            self.stats.rejected += 1
            self.stats.rejected_by_reason[_reason_class(reason)] += 1
            self.stats.last_reasons.append(f"{key}: {reason}")
        log.warning("rejected a message on %s: %s", key, reason)

    def _flight(self, drone_id: str, flight_id: str) -> _FlightState:
        k = (drone_id, flight_id)
        with self._lock:
            st = self._flights.get(k)
            if st is None:
                st = _FlightState(FlightDataset(self.root, drone_id, flight_id, self.fsync))
                self._flights[k] = st
            return st

    def _handle_frame(self, key: str, raw: bytes, fetched: bool) -> None:
        frame = decode(raw, Frame, drone_id=keys.drone_of(key))
        if fetched:
            _, flight, seq = keys.parse_store_key(key)
            if (flight, seq) != (frame.flight_id, frame.seq):
                raise MessageError(f"store reply for {flight}/{seq} holds frame {frame.flight_id}/{frame.seq}")
        st = self._flight(frame.drone_id, frame.flight_id)
        with self._lock:
            self.stats.received += 1
        if frame.seq not in st.dataset:  # a duplicate is not decoded again
            _check_image(frame, st.dataset.image_size())
        written = st.dataset.add(frame)
        with self._lock:
            if written:
                self.stats.written += 1
                self.stats.fetched += int(fetched)
            else:
                self.stats.duplicates += 1
            st.missing_since.pop(frame.seq, None)
            st.next_try.pop(frame.seq, None)
        if written and self.on_frame is not None:
            try:
                self.on_frame(frame, time.time())
            except Exception as e:  # an observer (the live view) must never stop ingest
                log.warning("on_frame hook failed for %s/%s #%d: %s", frame.drone_id, frame.flight_id, frame.seq, e)

    def _handle_status(self, key: str, raw: bytes) -> None:
        status = decode(raw, Status, drone_id=keys.drone_of(key))
        self.statuses[status.drone_id] = status
        if status.flight_id:
            st = self._flight(status.drone_id, status.flight_id)
            with self._lock:
                st.announced_last = max(st.announced_last, status.last_seq)

    # -- gaps and files

    def total_frames(self) -> int:
        """Frames in the datasets, including those a previous run wrote."""
        with self._lock:
            return sum(len(st.dataset) for st in self._flights.values())

    def frames(self, drone_id: str, flight_id: str) -> int:
        """Frames of one flight in its dataset so far."""
        return len(self._flight(drone_id, flight_id).dataset)

    def missing(self) -> dict[tuple[str, str], list[int]]:
        """Sequence numbers known to exist on a drone but not yet in the dataset: per flight the
        lowest :data:`GAP_WINDOW` of them (the next ones once those are in), so the cost is the
        frames held, never the highest number a drone announced."""
        out = {}
        with self._lock:
            items = list(self._flights.items())
        for k, st in items:
            have = st.dataset.seqs()
            gaps = _gaps(have, max(st.announced_last, have[-1] if have else -1), GAP_WINDOW)
            if gaps:
                out[k] = gaps
        return out

    def _housekeep(self) -> None:
        last_files = 0.0
        while not self._stop.wait(0.05):
            try:
                self._fetch_missing()
                if time.monotonic() - last_files > 0.5:
                    self.flush()
                    last_files = time.monotonic()
            except Exception as e:  # a full disk, a bug: counted, logged, and the next round tries again
                kind = f"housekeeping: {type(e).__name__}"
                with self._lock:
                    self.stats.thread_errors[kind] += 1
                    n = self.stats.thread_errors[kind]
                if n in (1, 10, 100) or n % 1000 == 0:
                    log.error("ingest housekeeping failed (%d times so far): %s", n, e)
                self._stop.wait(0.5)

    def _fetch_missing(self) -> None:
        now = time.monotonic()
        for (drone, flight), gaps in self.missing().items():
            st = self._flight(drone, flight)
            for seq in gaps:
                if self._stop.is_set():
                    return
                with self._lock:
                    first = st.missing_since.setdefault(seq, now)
                    due = st.next_try.get(seq, first + self.gap_grace_s)
                if now < due:
                    continue
                if not self._fetch(drone, flight, seq):
                    with self._lock:
                        st.next_try[seq] = now + min(5.0, 0.2 + (now - first))  # back off

    def _fetch(self, drone: str, flight: str, seq: int) -> bool:
        key = keys.store_frame(drone, flight, seq)
        try:  # every reply taken before any is handled: a handler that raises leaves no query half-read
            replies = list(self.session.get(key, timeout=self.fetch_timeout_s))
        except zenoh.ZError as e:
            log.warning("fetch of %s failed: %s", key, e)
            replies = []
        for reply in replies:
            if reply.ok is None:
                continue
            try:
                self._handle_frame(key, reply.ok.payload.to_bytes(), fetched=True)
                return True
            except MessageError as e:
                self._reject(key, str(e))
        with self._lock:
            self.stats.fetch_failures += 1
        return False

    def flush(self) -> None:
        """Write every changed ``transforms.json``, the merged one and the stats file (one
        flush at a time: the housekeeping thread's and a caller's, such as the mission's)."""
        with self._flush_lock:
            with self._lock:
                flights = [st.dataset for st in self._flights.values()]
            changed = False
            for ds in flights:
                if ds.dirty and len(ds):
                    ds.write_transforms()
                    changed = True
            if changed or self._merged_stale:
                self._merged_stale = True
                write_merged(self.root, [d for d in flights if len(d)], self.fsync)
                self._merged_stale = False
            with self._lock:
                body = {**self.stats.to_dict(), "flights": {f"{d.drone_id}/{d.flight_id}": len(d) for d in flights}}
            atomic_write(self.root / "ingest_stats.json", json.dumps(body, indent=1).encode(), fsync=False)
