"""Indoor flight: the onboard agent (own process) takes its poses from a Vicon system — the
simulated one (own process, the DataStream protocol over TCP, tracking the sim vehicle in a
turned and offset mocap frame, with latency) read by the real DataStream SDK client — and
forwards them to the autopilot; the survey's frames reach the ground tagged 'mocap', at the
poses flown."""

import json

import numpy as np
import pytest

from ..conftest import optional_module  # noqa: E402

optional_module("pyvicon_datastream")

from flynerf.ground.ingest import Ingest  # noqa: E402
from flynerf.shared.survey import load_poses, rectangle_survey, save_poses  # noqa: E402
from flynerf.shared.zconfig import ZenohSettings, open_session  # noqa: E402

from ..conftest import free_port, wait_for  # noqa: E402
from ..onboard.test_flight import udp_port  # noqa: E402

M2W = "--mocap-to-world=3,-2,0,90"


@pytest.mark.timeout(180)
def test_agent_flies_its_survey_on_vicon_poses(procs, tmp_path):
    vport, tport, zport, mport = udp_port(), udp_port(), free_port(), free_port()
    save_poses(tmp_path / "survey.json", rectangle_survey((-7, -9), (7, 7), 7.0, (0, 0, 1.2), margin_m=2.0, n_poses=4))
    procs.flynerf("sim", "vehicle", "--port", str(vport), "--truth-port", str(tport), "--scene", "pillars", name="vehicle")
    vicon = procs.flynerf("sim", "vicon", "--truth", f"127.0.0.1:{tport}", "--port", str(mport), "--subject", "d1",
                          "--latency", "0.03", M2W, name="vicon")
    agent = procs.flynerf("onboard", "agent", "--drone", "d1", "--store", str(tmp_path / "store"),
                          "--mavsdk", f"udpin://127.0.0.1:{vport}", "--pose-source", f"vicon:127.0.0.1:{mport}", M2W,
                          "--sim-scene", "pillars", "--sim-truth", f"127.0.0.1:{tport}", "--downscale", "24",
                          "--survey", str(tmp_path / "survey.json"), "--survey-speed", "4",
                          "--listen", f"tcp/127.0.0.1:{zport}", "--no-multicast-scouting",
                          "--insecure-unsigned-plans", name="agent")  # it flies its survey only
    with open_session(ZenohSettings.loopback(zport, listen=False)) as s, Ingest(s, tmp_path / "ground") as ing:
        def st():
            assert agent.poll() is None, agent.log_path.read_text(errors="replace")[-2000:]
            assert vicon.poll() is None, vicon.log_path.read_text(errors="replace")[-2000:]
            return ing.statuses.get("d1")

        wait_for(lambda: st() and st().state in ("waiting_plan", "aborted"), 150, "the survey to end")
        assert st().state == "waiting_plan", st().message
        wait_for(lambda: ing.total_frames() == 4 and not ing.missing(), 10, "the survey's frames")
    flight = tmp_path / "ground" / "d1" / "survey"
    assert {json.loads(m.read_text())["pose_source"] for m in (flight / "meta").glob("*.json")} == {"mocap"}
    meta = json.loads((flight / "transforms.json").read_text())
    pos = np.array([np.array(f["transform_matrix"])[:3, 3] for f in meta["frames"]])
    assert np.allclose(pos, [p.position_m for p in load_poses(tmp_path / "survey.json")], atol=0.35)
