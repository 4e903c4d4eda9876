"""A simulated motion-capture peer: the vehicle's true pose, sampled at ``rate_hz``, delivered
``latency_s`` late with ``noise_m`` of position noise, stamped with its capture time — what a
Vicon DataStream client hands a pose source."""

from __future__ import annotations

import threading
import time

import numpy as np

__all__ = ["SimMocap"]


class SimMocap:
    def __init__(self, vehicle, on_pose, rate_hz: float = 100.0, latency_s: float = 0.01, noise_m: float = 0.0,
                 world2mocap: np.ndarray | None = None, seed: int = 0):
        self.vehicle = vehicle
        self.on_pose = on_pose
        self.rate_hz = rate_hz
        self.latency_s = latency_s
        self.noise_m = noise_m
        self.world2mocap = np.eye(4) if world2mocap is None else np.asarray(world2mocap, dtype=float)
        self._rng = np.random.default_rng(seed)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sim-mocap", daemon=True)
        self.sent = 0

    def _run(self) -> None:
        pending = []
        while not self._stop.wait(1.0 / self.rate_hz):
            body = self.vehicle.true_body2world()
            t = time.time()
            pos = body[:3, 3] + self._rng.normal(0, self.noise_m, 3) * (self.noise_m > 0)
            rot = body[:3, :3]
            m = self.world2mocap
            pending.append((t, m[:3, :3] @ pos + m[:3, 3], m[:3, :3] @ rot))
            while pending and time.time() - pending[0][0] >= self.latency_s:
                self.on_pose(*pending.pop(0))
                self.sent += 1

    def start(self) -> "SimMocap":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)

    def __enter__(self) -> "SimMocap":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
