"""The simulated camera's side of the truth channel: ask a sim vehicle (maybe in another
process) where it really is, to render what a camera on it would see."""

from __future__ import annotations

import socket

import numpy as np

__all__ = ["TruthClient", "TruthError"]


class TruthError(RuntimeError):
    pass


class TruthClient:
    def __init__(self, host: str, port: int, timeout_s: float = 0.5):
        self.addr = (host, int(port))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.settimeout(timeout_s)

    @classmethod
    def parse(cls, spec: str) -> "TruthClient":
        """``HOST:PORT``."""
        host, _, port = spec.rpartition(":")
        if not host or not port.isdigit():
            raise ValueError(f"truth address must be HOST:PORT, got {spec!r}")
        return cls(host, int(port))

    def ned_yaw(self) -> tuple[np.ndarray, float]:
        import msgpack

        for _ in range(3):
            self.sock.sendto(b"?", self.addr)
            try:
                data, _ = self.sock.recvfrom(256)
            except TimeoutError:
                continue
            v = msgpack.unpackb(data)
            return np.array(v[1:4], float), float(v[4])
        raise TruthError(f"the sim vehicle's truth channel at {self.addr[0]}:{self.addr[1]} does not answer")

    def body2world(self) -> np.ndarray:
        from .vehicle import body2world_from_ned_yaw

        return body2world_from_ned_yaw(*self.ned_yaw())

    def close(self) -> None:
        self.sock.close()
