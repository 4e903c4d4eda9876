"""A NeRF trained while a flight streams: it starts on the flight's first frames and takes the
new ones as they are ingested, its steps paced by the frames in over the flight's planned
captures, so that the flight's end finds most of its budget done (flight I during the survey,
flight II during the plan's captures, in one flight)."""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass
from typing import Callable

from flynerf.ground.nerf.data import NerfDataset, load_dataset
from flynerf.ground.nerf.trainer import Trainer

from .stages import MissionError, MissionStopped

__all__ = ["Growth", "grow_with_flight"]


@dataclass
class Growth:
    """What :func:`grow_with_flight` did: the trainer as the flight ended (None: it never started,
    or the training set stopped being one it could grow), its growths, the frames it started on."""
    trainer: Trainer | None
    grows: int
    started_on: int

    def record(self) -> dict:
        tr = self.trainer
        return {"steps": tr.step if tr else 0, "images": len(tr.ds.train_idx) if tr else 0,
                "started_on": self.started_on if tr else 0, "grows": self.grows,
                "train_s": round(tr.elapsed_s, 1) if tr else 0.0}


def grow_with_flight(m, flight: str, name: str, flights: list[str], start: Callable[[NerfDataset], Trainer],
                     *, share: float, steps: int | None, seconds: float, planned: Callable[[], int],
                     start_at: Callable[[int], float] = lambda planned: 1, min_frames: int = 1,
                     before_chunk=lambda tr, planned: None, after: str = "after the flight") -> Growth:
    """Train while mission ``m``'s drone flies ``flight``, until it has ended with every frame in.

    The training set is ``m``'s ``name`` over ``flights`` as it stands; ``start(ds)`` makes the
    trainer once ``start_at(planned)`` frames are in (or the flight is over, with ``min_frames``),
    and each ``grow_every_frames`` new frames grow it. It spends ``share`` of ``steps`` (and of
    ``seconds``) paced by the frames in over ``planned()``, in chunks under the compute lock, with
    ``before_chunk(trainer, planned)`` before each. A new
    training set the run cannot take (the input filter changed its mind on an earlier frame)
    ends the growth: the NeRF trains ``after``."""
    c, ing, did = m.cfg, m.ingest, m.cfg.drone_id
    lock = m.stage.compute_lock or contextlib.nullcontext()
    g = Growth(None, 0, 0)
    trained, t0, broken = 0, time.monotonic(), False
    budget = steps if steps is not None else 10**9
    while True:
        if m.stop.is_set():
            raise MissionStopped(f"stopped while waiting for flight {flight}")
        if time.monotonic() - t0 > c.flight_timeout_s:
            raise MissionError(f"flight {flight} did not finish within {c.flight_timeout_s:.0f} s")
        n, ended, p = ing.frames(did, flight), m.drone.flight_over(flight), planned()
        due = ended or (n >= start_at(p) if g.trainer is None else n - trained >= c.grow_every_frames)
        if not broken and n > trained and n >= min_frames and due:
            ing.flush()
            ds = load_dataset(m.training_set(name, flights), holdout_every=0)
            with lock:
                try:
                    if g.trainer is None:
                        g.trainer, g.started_on = start(ds), n
                    else:
                        g.grows += int(g.trainer.grow(ds) > 0)
                except ValueError as e:
                    m.say(f"  the running NeRF cannot take the new training set ({e}): it trains {after}")
                    g.trainer, broken = None, True
            trained = n
        if ended:
            return g
        tr = g.trainer
        paced = share * (min(1.0, n / p) if p else 0.0)  # what the frames in have earned
        if tr is not None and tr.step < budget * paced and tr.elapsed_s < seconds * paced:
            before_chunk(tr, p)

            def enough(paced=paced):
                return (tr.step >= budget * paced or tr.elapsed_s >= seconds * paced or m.stop.is_set()
                        or ing.frames(did, flight) - trained >= c.grow_every_frames or m.drone.flight_over(flight))

            with lock:  # a chunk of steps, until the pace is met, new frames are due or the flight is over
                tr.fit(seconds=seconds, steps=steps, progress=False, should_stop=enough)
        else:
            time.sleep(0.2)
