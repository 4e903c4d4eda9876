"""The Rerun live view writes a real recording (rerun-sdk), read back with Rerun's own CLI."""

import subprocess
import sys

import numpy as np
import pytest

from ..conftest import optional_module  # noqa: E402

optional_module("rerun")

from flynerf.ground.liveview import LiveView, LiveViewError  # noqa: E402
from flynerf.shared.codec import encode_jpeg  # noqa: E402
from flynerf.shared.messages import CapturePose, Frame, Intrinsics  # noqa: E402


def entities(path) -> str:
    r = subprocess.run([sys.executable, "-m", "rerun", "rrd", "print", str(path)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout


def test_live_view_records_frames_quality_plan_and_clouds(tmp_path):
    path = tmp_path / "live.rrd"
    view = LiveView(str(path), name="t")
    intr = Intrinsics(32, 24, 30.0, 30.0, 16.0, 12.0)
    for seq in range(3):
        view.frame(Frame("d1", "survey", seq, 1000.0 + seq, (seq, 0.0, 5.0), (1.0, 0.0, 0.0, 0.0), intr,
                         encode_jpeg(np.full((24, 32, 3), 80 * seq, np.uint8), 90)))
    pos = np.random.default_rng(0).uniform(-5, 5, (20, 3))
    probs = np.linspace(0, 1, 20)
    view.quality(pos, probs, 0.7, low=probs < 0.3, outlier=probs > 0.95)
    view.plan([0, 0, 2], [CapturePose((1.0, 2.0, 3.0), 0.0, -10.0), CapturePose((2.0, 2.0, 3.0), 0.0, 0.0, capture=False)])
    view.point_cloud("II", pos, np.full((20, 3), 0.5))
    view.close()
    out = entities(path)
    for e in ("/world/d1/survey/camera/image", "/world/d1/survey/path", "/world/quality/probability",
              "/world/quality/low_regions", "/world/plan/route", "/world/plan/captures", "/world/reconstruction/II"):
        assert e in out, e
    assert "EncodedImage" in out and "Pinhole" in out and view.logged == 3


def test_bad_target():
    with pytest.raises(LiveViewError, match="--rerun takes"):
        LiveView("nowhere")
