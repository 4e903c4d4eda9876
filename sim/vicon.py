"""A simulated Vicon system: a TCP server speaking the DataStream wire protocol (CGStream) that
the real Vicon DataStream SDK client (pyvicon-datastream) connects to, streaming the sim
vehicle's true pose as one rigid-body subject.

What it speaks, read from the SDK's own client (MIT-licensed sources in the pyvicon-datastream
sdist): every message is a packet ``[Objects id, length]`` of blocks ``[object id, length,
payload]``; little-endian PODs, strings and vectors as a UInt32 count then the items. On
connect the server lists the objects it can send (ObjectEnums); the client answers with the
ones it wants, asks for frames (RequestFrame: streaming on = ServerPush, off = one frame per
call = ClientPull; RequestNextFrame = the next new frame, PreFetch) and pings. Each frame
packet carries Contents, StreamInfo (the frame period in 135 MHz ticks), SubjectInfo (one
subject, one root segment), FrameInfo (the frame number), LatencyInfo (seconds),
GlobalSegments and LocalSegments (translation in millimetres, rotation as a row-major 3x3,
segment -> world), whichever of them the client asked for.

Latency is simulated: a frame describes the pose ``latency_s`` before it is sent and says so
in its LatencyInfo, as a real system reports its processing delay.
"""

from __future__ import annotations

import logging
import socket
import struct
import threading
import time

import numpy as np

__all__ = ["SimVicon"]

log = logging.getLogger(__name__)

OBJECTS = 0x1A2B0001
OBJECT_ENUMS, REQUEST_FRAME, KEEP_ALIVE, CONTENTS, FILTER, REQUEST_NEXT_FRAME = 100001, 100002, 100003, 100004, 100007, 100008
STREAM_INFO, SUBJECT_INFO, FRAME_INFO, LOCAL_SEGMENTS, GLOBAL_SEGMENTS, LATENCY_INFO, PING = 1, 2, 5, 8, 9, 26, 42
SENDABLE = (CONTENTS, STREAM_INFO, SUBJECT_INFO, FRAME_INFO, LATENCY_INFO, GLOBAL_SEGMENTS, LOCAL_SEGMENTS)
TICKS_PER_S = 135_000_000


def _u32(v: int) -> bytes:
    return struct.pack("<I", v)


def _str(s: str) -> bytes:
    b = s.encode()
    return _u32(len(b)) + b


def _block(kind: int, payload: bytes) -> bytes:
    return _u32(kind) + _u32(len(payload)) + payload


def _enum_set(values) -> bytes:
    values = sorted(set(values))
    return _u32(len(values)) + b"".join(_u32(v) for v in values)


class _Conn:
    def __init__(self, sock: socket.socket):
        self.sock = sock
        self.wanted: set[int] = set()
        self.streaming = False
        self.pull = 0  # frames asked for one at a time
        self.next_frames = 0  # RequestNextFrame: new frames to send when they come
        self.lock = threading.Lock()
        self.alive = True

    def send(self, data: bytes) -> None:
        with self.lock:
            try:
                self.sock.sendall(data)
            except OSError:
                self.alive = False


class SimVicon:
    """Serves ``pose_fn() -> (position_m, body2world 3x3)`` (the vehicle's truth, in the mocap
    frame) as subject ``subject`` on ``port`` (0 = pick one) at ``rate_hz``."""

    def __init__(self, pose_fn, subject: str = "drone1", port: int = 0, rate_hz: float = 100.0, latency_s: float = 0.01,
                 noise_m: float = 0.0, seed: int = 0, host: str = "127.0.0.1"):
        self.pose_fn = pose_fn
        self.subject = subject
        self.rate_hz = rate_hz
        self.latency_s = latency_s
        self.noise_m = noise_m
        self._rng = np.random.default_rng(seed)
        self._srv = socket.create_server((host, port))
        self.port = self._srv.getsockname()[1]
        self._conns: list[_Conn] = []
        self._stop = threading.Event()
        self.frame = 0
        self.sent_frames = 0
        self.history: list[tuple[int, float, np.ndarray, np.ndarray]] = []  #: (frame, t_pose, position, rotation), last 10 s
        self._latest: bytes | None = None
        self._threads = [threading.Thread(target=self._accept, name="vicon-accept", daemon=True),
                         threading.Thread(target=self._frames, name="vicon-frames", daemon=True)]

    # -- frames

    def _frame_packet(self, frame: int, pos_m: np.ndarray, rot: np.ndarray, wanted: set[int]) -> bytes:
        t_mm = struct.pack("<3d", *(pos_m * 1000.0))
        r = struct.pack("<9d", *rot.reshape(-1))  # row-major, segment -> world
        seg = _u32(1) + t_mm + r
        objs = {
            STREAM_INFO: struct.pack("<q", int(round(TICKS_PER_S / self.rate_hz))),
            # one subject, id 1; its root segment (parent 0), id 1, same name; no markers
            SUBJECT_INFO: _u32(1) + _str(self.subject) + _u32(1) + _u32(0) + _u32(1) + struct.pack("<6f", *([0.0] * 6))
            + _str(self.subject) + _u32(0) + _u32(0),
            FRAME_INFO: _u32(frame),
            LATENCY_INFO: _u32(1) + _str("Simulated tracking") + struct.pack("<d", self.latency_s),
            GLOBAL_SEGMENTS: _u32(1) + _u32(1) + seg,
            LOCAL_SEGMENTS: _u32(1) + _u32(1) + seg,
        }
        kinds = [k for k in objs if k in wanted]
        contents = _u32(len(kinds)) + b"".join(_u32(k) + _u32(0) for k in sorted(kinds)) + _u32(0)
        body = (_block(CONTENTS, contents) if CONTENTS in wanted else b"") + b"".join(_block(k, objs[k]) for k in kinds)
        return _block(OBJECTS, body)

    def _frames(self) -> None:
        pending: list[tuple[float, int, np.ndarray, np.ndarray]] = []
        period = 1.0 / self.rate_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            next_t += period
            self._stop.wait(max(0.0, next_t - time.monotonic()))
            try:
                pos, rot = self.pose_fn()
            except Exception as e:  # the vehicle not up yet: no subject this frame
                log.debug("no pose: %s", e)
                continue
            pos = np.asarray(pos, float) + (self._rng.normal(0, self.noise_m, 3) if self.noise_m > 0 else 0.0)
            self.frame += 1
            now = time.time()
            pending.append((now, self.frame, pos, np.asarray(rot, float)[:3, :3]))
            self.history.append((self.frame, now, pos, np.asarray(rot, float)[:3, :3]))
            while self.history and now - self.history[0][1] > 10.0:
                self.history.pop(0)
            while pending and time.time() - pending[0][0] >= self.latency_s - 1e-4:
                _, frame, p, r = pending.pop(0)
                for c in list(self._conns):
                    if not c.alive:
                        self._conns.remove(c)
                        continue
                    send = c.streaming or c.pull > 0 or c.next_frames > 0
                    if send:
                        c.pull = max(0, c.pull - 1)
                        c.next_frames = max(0, c.next_frames - 1)
                        c.send(self._frame_packet(frame, p, r, c.wanted))
                        self.sent_frames += 1

    # -- connections

    def _accept(self) -> None:
        self._srv.settimeout(0.2)
        while not self._stop.is_set():
            try:
                sock, _ = self._srv.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            c = _Conn(sock)
            c.send(_block(OBJECTS, _block(OBJECT_ENUMS, _enum_set(SENDABLE))))
            self._conns.append(c)
            threading.Thread(target=self._serve, args=(c,), name="vicon-conn", daemon=True).start()

    @staticmethod
    def _recv(sock: socket.socket, n: int) -> bytes:
        buf = b""
        while len(buf) < n:
            chunk = sock.recv(n - len(buf))
            if not chunk:
                raise ConnectionError("client closed")
            buf += chunk
        return buf

    def _serve(self, c: _Conn) -> None:
        sock = c.sock
        sock.settimeout(0.5)
        try:
            while not self._stop.is_set() and c.alive:
                try:
                    head = self._recv(sock, 8)
                except TimeoutError:
                    continue
                kind, length = struct.unpack("<II", head)
                body = self._recv(sock, length)
                if kind != OBJECTS:
                    raise ConnectionError(f"not a CGStream packet (id {kind:#x})")
                off = 0
                while off + 8 <= len(body):
                    k, n = struct.unpack_from("<II", body, off)
                    payload = body[off + 8: off + 8 + n]
                    off += 8 + n
                    if k == OBJECT_ENUMS:
                        (count,) = struct.unpack_from("<I", payload)
                        c.wanted = set(struct.unpack_from(f"<{count}I", payload, 4))
                    elif k == REQUEST_FRAME:
                        c.streaming = bool(payload[0])
                        if not c.streaming:
                            c.pull += 1
                    elif k == REQUEST_NEXT_FRAME:
                        c.next_frames += 1
                    elif k == PING:
                        c.send(_block(OBJECTS, _block(PING, payload)))
                    # KeepAlive, Filter, ApexHaptics: nothing to do here
        except (ConnectionError, OSError) as e:
            log.debug("vicon client gone: %s", e)
        finally:
            c.alive = False
            try:
                sock.close()
            except OSError:
                pass

    def start(self) -> "SimVicon":
        for t in self._threads:
            t.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._srv.close()
        for c in self._conns:
            try:
                c.sock.close()
            except OSError:
                pass
        for t in self._threads:
            t.join(timeout=2)

    def __enter__(self) -> "SimVicon":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
