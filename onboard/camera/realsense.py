"""The Intel RealSense D435i through pyrealsense2: colour, and depth aligned to colour when
asked, at a configurable resolution and rate — from the live camera, from a recording
(``.db3``, librealsense's ROS 2 bag, or an older ``.bag``), or from any ``rs.device`` handed in
(tests drive it with ``rs.software_device``).

The same sensor-level path serves all three: the colour (and depth) sensor is opened on the
matching stream profile and started into its own ``rs.frame_queue``; a reader thread pairs
each colour frame with the depth frame of the same moment (within half a frame period; from a
live camera a colour frame whose depth does not come within two periods goes on without it,
from a recording only once a later depth frame has come or the recording has ended — a
recording is paused until every sensor listens, so its first frames keep their depth), aligns the
depth to the colour camera (:func:`align_depth_to_colour`: librealsense's ``rs.align`` needs
frame sets its syncer builds, and its syncer does not pair frames of software devices or of
their recordings) and turns them into a :class:`CapturedImage`, kept in a short queue: from
a live camera the newest win when nobody reads; a recording waits for its reader and
delivers every frame.

Intrinsics and distortion come from the device's colour stream profile. librealsense's
Brown-Conrady family maps onto our OpenCV (k1, k2, p1, p2); the D435i's colour stream reports
Inverse Brown-Conrady with all-zero coefficients, so nothing is lost there. A non-zero k3 does
not fit our 4-term model and is refused with the reason rather than silently dropped.

Timestamps: each frame's time is taken at the middle of its exposure where the frame carries
the sensor-timestamp metadata (the frame timestamp minus the readout time), then put on the
capture clock (host ``time.time()``, the clock the pose sources stamp with):

* ``global_time`` — librealsense already maps the device clock to host time: used as it is;
* ``system_time`` — the host's arrival time: used as it is (no better is known);
* ``hardware_clock`` — the device's own clock, mapped by :class:`DeviceClock`; from a
  recording, moved by one offset fixed at its first frame, so the recording's spacing holds
  however fast it is played.
"""

from __future__ import annotations

import collections
import logging
import queue
import threading
import time
from pathlib import Path

import numpy as np

from flynerf.shared.messages import Intrinsics

from .base import CapturedImage

__all__ = ["CameraError", "DeviceClock", "RealSenseCamera", "intrinsics_from_rs", "align_depth_to_colour"]

log = logging.getLogger(__name__)


class CameraError(RuntimeError):
    """The camera cannot be opened or stopped delivering; the message says what to check."""


def _rs():
    try:
        import pyrealsense2 as rs
    except ImportError as e:  # the optional extra: pip install 'flynerf[realsense]' (needs libusb-1.0)
        raise CameraError(f"the RealSense camera needs pyrealsense2 (pip install 'flynerf[realsense]', "
                          f"apt install libusb-1.0-0): {e}") from None
    return rs


class DeviceClock:
    """Maps a device clock (ms) onto the host clock (s).

    Each frame gives ``host_arrival - device_time`` = clock offset + transport delay; the
    delay is never negative, so the smallest value over a sliding window of frames is the
    offset plus the *least* delay seen — the best bound available without a hardware sync
    line — and the window lets it follow the two clocks' drift. A device clock that jumps
    back (a camera reset) starts the window afresh.
    """

    def __init__(self, window: int = 600):
        self._offsets: collections.deque = collections.deque(maxlen=window)
        self._last_dev_ms: float | None = None

    def map(self, device_ms: float, host_arrival_s: float) -> float:
        if self._last_dev_ms is not None and device_ms < self._last_dev_ms - 1.0:
            self._offsets.clear()
        self._last_dev_ms = device_ms
        self._offsets.append(host_arrival_s - device_ms / 1000.0)
        return device_ms / 1000.0 + min(self._offsets)


def intrinsics_from_rs(ri, check_k3: bool = True) -> Intrinsics:
    """Our :class:`Intrinsics` from an ``rs.intrinsics``."""
    rs = _rs()
    coeffs = [float(c) for c in ri.coeffs]
    brown = (rs.distortion.brown_conrady, rs.distortion.inverse_brown_conrady, rs.distortion.modified_brown_conrady)
    if ri.model == rs.distortion.none or not any(coeffs):
        dist = None
    elif ri.model in brown:
        if check_k3 and abs(coeffs[4]) > 1e-9:
            raise CameraError(f"the colour stream's distortion has k3={coeffs[4]:g}, which the 4-term (k1, k2, p1, p2) "
                              f"model of our datasets cannot hold")
        dist = tuple(coeffs[:4])
    else:
        raise CameraError(f"the colour stream's distortion model {ri.model} is not Brown-Conrady; "
                          f"FlyNeRF takes OpenCV (k1, k2, p1, p2) only")
    return Intrinsics(int(ri.width), int(ri.height), float(ri.fx), float(ri.fy), float(ri.ppx), float(ri.ppy), dist)


def _distort(x: np.ndarray, y: np.ndarray, dist) -> tuple[np.ndarray, np.ndarray]:
    if dist is None:
        return x, y
    k1, k2, p1, p2 = dist
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2
    return (x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
            y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)


def align_depth_to_colour(depth_m: np.ndarray, depth_intr: Intrinsics, colour_intr: Intrinsics,
                          depth2colour: np.ndarray) -> np.ndarray:
    """Depth (metres, 0 = none) reprojected into the colour camera's pixels: every depth pixel
    lifted to 3D, moved by the depth->colour extrinsics (4x4), projected with the colour
    intrinsics and distortion, covering the colour pixels within half a pixel of where it
    lands; where several land on one pixel the nearest wins."""
    h, w = depth_m.shape
    v, u = np.nonzero(depth_m > 0)
    z = depth_m[v, u].astype(np.float64)
    pts = np.stack([(u - depth_intr.cx) / depth_intr.fx * z, (v - depth_intr.cy) / depth_intr.fy * z, z])
    pc = depth2colour[:3, :3] @ pts + depth2colour[:3, 3:4]
    ok = pc[2] > 1e-6
    x, y = _distort(pc[0, ok] / pc[2, ok], pc[1, ok] / pc[2, ok], colour_intr.distortion)
    px, py, zc = x * colour_intr.fx + colour_intr.cx, y * colour_intr.fy + colour_intr.cy, pc[2, ok]
    out = np.full((colour_intr.height, colour_intr.width), np.inf)
    # each depth pixel covers a pixel-sized footprint around where it lands: the one or two
    # colour pixel centres within half a pixel each way (no holes where it lands between two)
    for cu in (np.ceil(px - 0.5), np.floor(px + 0.5)):
        for cv in (np.ceil(py - 0.5), np.floor(py + 0.5)):
            cu_i, cv_i = cu.astype(np.int64), cv.astype(np.int64)
            inside = (cu_i >= 0) & (cu_i < colour_intr.width) & (cv_i >= 0) & (cv_i < colour_intr.height)
            np.minimum.at(out, (cv_i[inside], cu_i[inside]), zc[inside])
    out[np.isinf(out)] = 0.0
    return out.astype(np.float32)


class RealSenseCamera:
    """Colour (+ aligned depth) frames from a D435i, a recording or a given ``rs.device``.

    ``width``/``height``/``fps``: the colour profile wanted (a live camera must offer it; a
    recording plays what it holds); ``rate_hz`` (0 = every frame) thins what is delivered;
    ``serial`` picks one of several cameras; ``playback``: a recording's path, played in real
    time unless ``real_time=False``; ``device``: an ``rs.device`` to use instead of either.
    """

    def __init__(self, width: int = 1280, height: int = 720, fps: int = 30, depth: bool = False,
                 rate_hz: float = 0.0, serial: str | None = None, playback: str | Path | None = None,
                 real_time: bool = True, device=None, timeout_s: float = 5.0, queue_size: int = 4):
        rs = _rs()
        self.rs = rs
        self.depth = depth
        self.rate_hz = rate_hz
        self.timeout_s = timeout_s
        self._playback = None
        if device is not None:
            self.device = device
        elif playback is not None:
            path = Path(playback)
            if not path.is_file():
                raise CameraError(f"no RealSense recording at {path}")
            self._ctx = rs.context()
            try:
                self.device = self._ctx.load_device(str(path))
            except RuntimeError as e:
                raise CameraError(f"{path} is not a RealSense recording (.db3 or .bag): {e}") from None
            self._playback = self.device.as_playback()
            self._playback.set_real_time(real_time)
        else:
            self._ctx = rs.context()
            devs = list(self._ctx.query_devices())
            if serial is not None:
                devs = [d for d in devs if d.get_info(rs.camera_info.serial_number) == serial]
            if not devs:
                raise CameraError("no RealSense camera found" + (f" with serial {serial}" if serial else "") +
                                  " (USB 3 cable? udev rules from deploy/install-onboard.sh? the user in plugdev/video?)")
            self.device = devs[0]
        live = self._playback is None
        cs, cp = self._find(rs.stream.color, rs.format.rgb8, width, height, fps, live)
        self.intrinsics = intrinsics_from_rs(cp.as_video_stream_profile().get_intrinsics())
        self.fps = cp.fps()
        self._streams = [(cs, cp, rs.frame_queue(queue_size * 4, True))]
        self.depth_scale = None
        if depth:
            ds, dp = self._find(rs.stream.depth, rs.format.z16, width, height, fps, live, exact=False)
            self.depth_scale = float(ds.get_option(rs.option.depth_units)) if ds.supports(rs.option.depth_units) else 0.001
            self._depth_intr = intrinsics_from_rs(dp.as_video_stream_profile().get_intrinsics(), check_k3=False)
            e = dp.get_extrinsics_to(cp)
            self._depth2colour = np.eye(4)
            self._depth2colour[:3, :3] = np.array(e.rotation, float).reshape(3, 3).T  # librealsense: column-major
            self._depth2colour[:3, 3] = e.translation
            self._streams.append((ds, dp, rs.frame_queue(queue_size * 4, True)))
        self.serial = self.device.get_info(rs.camera_info.serial_number) if self.device.supports(rs.camera_info.serial_number) else ""
        self._clock = DeviceClock()
        self._play_offset_s: float | None = None
        self._q: queue.Queue = queue.Queue(maxsize=queue_size)
        self._stop = threading.Event()
        self._ended = threading.Event()
        self._last_t = -1e18
        self.delivered = 0
        self.dropped = 0
        self.without_depth = 0
        by_sensor: dict = {}
        for s, prof, fq in self._streams:
            by_sensor.setdefault(s, []).append((prof, fq))
        self._open = []
        if self._playback is not None:  # a recording plays from its first sensor's start: hold it until all listen
            self._playback.pause()
        for s, items in by_sensor.items():
            profiles = [prof for prof, _ in items]
            s.open(profiles if len(profiles) > 1 else profiles[0])
            if len(items) == 1:
                s.start(items[0][1])
            else:  # one sensor, two streams: route by stream type
                qs = {prof.stream_type(): fq for prof, fq in items}
                s.start(lambda f, qs=qs: qs[f.get_profile().stream_type()].enqueue(f))
            self._open.append(s)
        if self._playback is not None:
            self._playback.resume()
        self._thread = threading.Thread(target=self._run, name="realsense", daemon=True)
        self._thread.start()

    def _find(self, stream, fmt, width, height, fps, live: bool, exact: bool = True):
        """The sensor and profile for ``stream``: the exact size and rate on a live camera
        (depth: the nearest size at that rate), whatever the recording holds otherwise."""
        offers = []
        for s in self.device.query_sensors():
            for p in s.get_stream_profiles():
                if p.stream_type() == stream and p.format() == fmt:
                    offers.append((s, p))
        if not offers:
            raise CameraError(f"the camera offers no {stream} stream in {fmt}")
        if not live:
            return offers[0]

        def size(p):
            v = p.as_video_stream_profile()
            return v.width(), v.height()

        match = [(s, p) for s, p in offers if size(p) == (width, height) and p.fps() == fps]
        if match:
            return match[0]
        if not exact:
            at_rate = [(s, p) for s, p in offers if p.fps() == fps]
            if at_rate:
                return min(at_rate, key=lambda sp: abs(size(sp[1])[0] - width) + abs(size(sp[1])[1] - height))
        have = sorted({f"{size(p)[0]}x{size(p)[1]}@{p.fps()}" for _, p in offers})
        raise CameraError(f"the camera offers no {stream} {width}x{height}@{fps} in {fmt}; it offers {', '.join(have)}")

    def _capture_time(self, f, arrival_s: float) -> float:
        rs = self.rs
        t_ms = f.get_timestamp()
        md = rs.frame_metadata_value
        if f.supports_frame_metadata(md.frame_timestamp) and f.supports_frame_metadata(md.sensor_timestamp):
            # both in device microseconds: the readout time back to mid-exposure
            t_ms -= (f.get_frame_metadata(md.frame_timestamp) - f.get_frame_metadata(md.sensor_timestamp)) / 1000.0
        domain = f.get_frame_timestamp_domain()
        if domain == rs.timestamp_domain.hardware_clock:
            if self._playback is not None:  # a recording keeps its own spacing: one offset, from its first frame
                if self._play_offset_s is None:
                    self._play_offset_s = arrival_s - t_ms / 1000.0
                return t_ms / 1000.0 + self._play_offset_s
            return self._clock.map(t_ms, arrival_s)
        return t_ms / 1000.0

    def _deliver(self, img: CapturedImage) -> None:
        if self._playback is not None:  # a recording delivers every frame: wait for the reader
            while not self._stop.is_set():
                try:
                    self._q.put(img, timeout=0.1)
                    return
                except queue.Full:
                    pass
            return
        while True:
            try:
                self._q.put_nowait(img)
                return
            except queue.Full:  # nobody is reading: the oldest goes
                try:
                    self._q.get_nowait()
                    self.dropped += 1
                except queue.Empty:
                    pass

    def _run(self) -> None:
        rs = self.rs
        period_ms = 1000.0 / max(self.fps, 1)
        colour_q = self._streams[0][2]
        depth_q = self._streams[1][2] if self.depth else None
        pending: list = []  # (device ms, host capture s, rgb, waited-since monotonic)
        depths: list = []  # (device ms, depth metres)
        idle_since = time.monotonic()
        while not self._stop.is_set():
            got = False
            f = colour_q.poll_for_frame()
            if f:
                got = True
                now = time.time()
                t = self._capture_time(f, now)
                if self.rate_hz > 0 and t - self._last_t < 1.0 / self.rate_hz - 1e-4:
                    pass  # thinned out
                else:
                    self._last_t = t
                    v = f.as_video_frame()
                    rgb = np.array(v.get_data(), dtype=np.uint8, copy=True).reshape(v.get_height(), v.get_width(), 3)
                    pending.append((f.get_timestamp(), t, rgb, time.monotonic()))
            if depth_q is not None:
                d = depth_q.poll_for_frame()
                if d:
                    got = True
                    dm = np.asarray(d.as_video_frame().get_data(), dtype=np.uint16).astype(np.float32) * self.depth_scale
                    depths = (depths + [(d.get_timestamp(), dm)])[-8:]
            ended = (self._playback is not None and self._playback.current_status() == rs.playback_status.stopped
                     and not got and time.monotonic() - idle_since > 0.5)
            while pending:
                dev_ms, t, rgb, since = pending[0]
                depth_m = None
                if depth_q is not None:
                    match = [dm for dt, dm in depths if abs(dt - dev_ms) <= period_ms / 2]
                    later = any(dt > dev_ms + period_ms / 2 for dt, _ in depths)
                    if match:
                        depth_m = align_depth_to_colour(match[0], self._depth_intr, self.intrinsics, self._depth2colour)
                    elif not (later or ended or (self._playback is None
                                                 and time.monotonic() - since > 2 * period_ms / 1000 + 0.05)):
                        break  # its depth may still come (a recording's does, however late it is read)
                    else:
                        self.without_depth += 1
                pending.pop(0)
                self._deliver(CapturedImage(t, self.intrinsics, rgb=rgb, depth_m=depth_m))
            if got:
                idle_since = time.monotonic()
            elif ended:
                break
            else:
                time.sleep(0.002)
        self._ended.set()

    def read(self) -> CapturedImage | None:
        """The next frame; None once a recording has ended (or the camera was closed);
        CameraError when a live camera has sent nothing for ``timeout_s``."""
        deadline = time.monotonic() + self.timeout_s
        while True:
            try:
                img = self._q.get(timeout=0.05)
                self.delivered += 1
                return img
            except queue.Empty:
                if self._ended.is_set() and self._q.empty():
                    return None
                if time.monotonic() > deadline and self._playback is None:
                    raise CameraError(f"no frame from the RealSense {self.serial} in {self.timeout_s:.0f} s "
                                      f"(unplugged? USB bandwidth? another process holding it?)")

    def capture_after(self, t_s: float) -> CapturedImage:
        """The first frame exposed at or after ``t_s`` (host clock): what a trigger at a
        reached waypoint means for a free-running camera. Older queued frames are dropped."""
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            img = self.read()
            if img is None:
                raise CameraError("the RealSense stream ended")
            if img.t_capture_s >= t_s:
                return img
        raise CameraError(f"no RealSense frame exposed after t={t_s:.3f} within {self.timeout_s:.0f} s")

    def close(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=2)
        for s in self._open:
            try:
                s.stop()
                s.close()
            except RuntimeError as e:  # already stopped (a recording that ended)
                log.debug("closing a RealSense sensor: %s", e)

    def __enter__(self) -> "RealSenseCamera":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
