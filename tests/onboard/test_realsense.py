"""The RealSense camera through the real pyrealsense2, without hardware: a software D435i
(``rs.software_device``) injects frames, live and recorded to a ``.db3`` that is played back."""

import threading
import time

import numpy as np
import pytest

from ..conftest import optional_module  # noqa: E402

rs = optional_module("pyrealsense2")

from flynerf.onboard.camera.realsense import CameraError, DeviceClock, RealSenseCamera  # noqa: E402

W, H, FPS = 64, 48, 30


class SoftwareD435i:
    """A colour + depth software device with D435i-like intrinsics (and some distortion)."""

    def __init__(self, k3: float = 0.0, record: str | None = None):
        self.dev = rs.software_device()
        self.dev.register_info(rs.camera_info.name, "FlyNeRF software D435i")
        self.dev.register_info(rs.camera_info.serial_number, "SW0001")
        self.colour_sensor = self.dev.add_sensor("RGB Camera")
        self.depth_sensor = self.dev.add_sensor("Stereo Module")
        ci = self._intr(50.0, 51.0, 32.5, 23.5, [0.1, -0.05, 0.001, 0.002, k3])
        self.colour = self.colour_sensor.add_video_stream(self._vs(rs.stream.color, 1, 3, rs.format.rgb8, ci), True)
        self.depth = self.depth_sensor.add_video_stream(self._vs(rs.stream.depth, 2, 2, rs.format.z16, self._intr(50.0, 51.0, 32.5, 23.5, [0] * 5)), True)
        self.depth_sensor.add_read_only_option(rs.option.depth_units, 0.001)
        ext = rs.extrinsics()
        ext.rotation, ext.translation = [1, 0, 0, 0, 1, 0, 0, 0, 1], [0, 0, 0]
        self.depth.register_extrinsics_to(self.colour, ext)
        self.recorder = rs.recorder(record, self.dev) if record else None
        self.n = 0

    @staticmethod
    def _intr(fx, fy, cx, cy, coeffs):
        i = rs.intrinsics()
        i.width, i.height, i.fx, i.fy, i.ppx, i.ppy = W, H, fx, fy, cx, cy
        i.model, i.coeffs = rs.distortion.brown_conrady, coeffs
        return i

    @staticmethod
    def _vs(kind, uid, bpp, fmt, intr):
        v = rs.video_stream()
        v.type, v.index, v.uid, v.width, v.height, v.fps, v.bpp, v.fmt, v.intrinsics = kind, 0, uid, W, H, FPS, bpp, fmt, intr
        return v

    def device(self):
        return self.recorder or self.dev

    def push(self, rgb: np.ndarray, depth_mm: np.ndarray, t_ms: float) -> None:
        for sensor, prof, px, bpp in ((self.colour_sensor, self.colour, rgb, 3), (self.depth_sensor, self.depth, depth_mm, 2)):
            f = rs.software_video_frame()
            f.pixels, f.stride, f.bpp = np.ascontiguousarray(px), W * bpp, bpp
            f.timestamp, f.domain, f.frame_number = t_ms, rs.timestamp_domain.hardware_clock, self.n
            f.profile = prof.as_video_stream_profile()
            sensor.on_video_frame(f)
        self.n += 1


def frames(n):
    rng = np.random.default_rng(0)
    return [(rng.integers(0, 256, (H, W, 3), dtype=np.uint8), np.full((H, W), 1000 + 100 * i, np.uint16)) for i in range(n)]


def test_recorded_db3_plays_back_frames_intrinsics_depth_and_times(tmp_path):
    path = str(tmp_path / "flight.db3")
    sw = SoftwareD435i(record=path)
    cam = RealSenseCamera(W, H, FPS, device=sw.device(), depth=True)  # opening through the recorder records
    shots = frames(8)
    got_live = []
    for i, (rgb, d) in enumerate(shots):
        sw.push(rgb, d, 5000.0 + i * 1000.0 / FPS)
        got_live.append(cam.read())
    cam.close()
    del cam, sw
    assert all(g is not None for g in got_live)

    with RealSenseCamera(playback=path, depth=True, real_time=False) as cam:
        assert cam.intrinsics.width == W and cam.intrinsics.fx == pytest.approx(50.0) and cam.intrinsics.cy == pytest.approx(23.5)
        assert cam.intrinsics.distortion == pytest.approx((0.1, -0.05, 0.001, 0.002))
        got = []
        while (img := cam.read()) is not None:
            got.append(img)
    assert len(got) == len(shots)
    for g, (rgb, d) in zip(got, shots):
        assert np.array_equal(g.rgb, rgb)
        # aligned to colour (same intrinsics, identity extrinsics): the depth in metres
        assert np.median(np.abs(g.depth_m - d.astype(np.float32) / 1000)) < 1e-6
    dt = np.diff([g.t_capture_s for g in got])
    assert dt == pytest.approx(np.full(len(dt), 1.0 / FPS), abs=2e-3)


def test_live_software_camera_maps_the_device_clock_and_thins_the_rate():
    sw = SoftwareD435i()
    cam = RealSenseCamera(W, H, FPS, device=sw.device(), rate_hz=10)
    stop = threading.Event()

    def feed():
        for i, (rgb, d) in enumerate(frames(30)):
            if stop.is_set():
                return
            sw.push(rgb, d, 123456.0 + i * 1000.0 / FPS)  # a device clock unrelated to the host's
            time.sleep(1.0 / FPS)

    th = threading.Thread(target=feed)
    t0 = time.time()
    th.start()
    try:
        got = [cam.read() for _ in range(8)]
    finally:
        stop.set()
        th.join()
        cam.close()
    ts = np.array([g.t_capture_s for g in got])
    # on the host clock now: after the feed started, never in the future
    assert np.all(ts >= t0 - 0.05) and np.all(ts <= time.time())
    # 30 fps thinned to 10 Hz: about every third frame, never two closer than 0.1 s
    assert np.all(np.diff(ts) >= 0.0999) and np.mean(np.diff(ts)) < 0.15


def test_device_clock_mapping_is_bounded_by_the_least_delay():
    rng = np.random.default_rng(1)
    dev_ms = np.arange(0, 60_000, 33.3)
    true_host = 1.7e9 + dev_ms / 1000 * (1 + 20e-6)  # 20 ppm drift
    arrival = true_host + 0.004 + rng.exponential(0.006, len(dev_ms))  # 4 ms least delay + jitter
    c = DeviceClock(window=300)
    mapped = np.array([c.map(d, a) for d, a in zip(dev_ms, arrival)])
    err = mapped[300:] - true_host[300:]
    assert np.all(err >= 0) and np.all(err < 0.0065)  # never early; within the least delay + a little
    assert np.all(mapped <= arrival + 1e-9)


def test_clear_errors(tmp_path):
    with pytest.raises(CameraError, match="no RealSense recording"):
        RealSenseCamera(playback=tmp_path / "none.db3")
    (tmp_path / "junk.db3").write_bytes(b"not a bag")
    with pytest.raises(CameraError, match="not a RealSense recording"):
        RealSenseCamera(playback=tmp_path / "junk.db3")
    with pytest.raises(CameraError, match="k3"):
        RealSenseCamera(W, H, FPS, device=SoftwareD435i(k3=0.01).device())
    with pytest.raises(CameraError, match="offers no .*1920x1080@30"):
        RealSenseCamera(width=1920, height=1080, device=SoftwareD435i().device(), playback=None)


def test_agent_camera_from_a_recording_takes_frames_exposed_after_each_trigger(tmp_path):
    from flynerf.onboard.cli import _realsense_camera, build_parser
    from flynerf.onboard.pose import CameraMount

    path = str(tmp_path / "rec.db3")
    sw = SoftwareD435i(record=path)
    cam = RealSenseCamera(W, H, FPS, device=sw.device(), depth=True)
    shots = frames(20)
    for i, (rgb, d) in enumerate(shots):
        sw.push(rgb, d, 1000.0 + i * 1000.0 / FPS)
        cam.read()
        time.sleep(1.0 / FPS)
    cam.close()
    del cam, sw
    a = build_parser().parse_args(["agent", "--store", str(tmp_path / "s"), "--camera", f"realsense:{path}",
                                   "--rs-size", f"{W}x{H}", "--rs-depth"])
    capture, intr = _realsense_camera(a)
    assert intr.width == W and intr.distortion is not None
    seen = []
    for _ in range(3):
        t0 = time.time()
        rgb, t, depth = capture(CameraMount())
        assert t >= t0 and depth.shape == (H, W)
        seen.append(next(k for k, (r, _) in enumerate(shots) if np.array_equal(r, rgb)))
        time.sleep(0.1)
    assert seen == sorted(seen) and len(set(seen)) == 3
    a = build_parser().parse_args(["agent", "--store", str(tmp_path / "s"), "--camera", f"realsense:{tmp_path}/none.db3"])
    with pytest.raises(SystemExit, match="no RealSense recording"):
        _realsense_camera(a)
