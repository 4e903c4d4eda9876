"""The onboard agent as a service, in its own process, flying the sim vehicle (another
process) through the real MAVSDK and taking plans from a ground station over real Zenoh."""

import dataclasses
import json
import os
import signal
import time

import numpy as np
import pytest

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from flynerf.ground.ingest import Ingest
from flynerf.ground.plansend import make_plan, send_plan
from flynerf.onboard.store import CaptureStore
from flynerf.shared.signing import public_key_of
from flynerf.shared.messages import CapturePose
from flynerf.shared.survey import rectangle_survey, save_poses
from flynerf.shared.zconfig import ZenohSettings, open_session

from ..conftest import free_port, wait_for
from ..onboard.test_flight import udp_port

SCENE = "pillars"
KEY = Ed25519PrivateKey.generate()  #: the ground station's; the agent trusts its public key


def start(procs, tmp_path, vport, tport, zport, name="agent"):
    return procs.flynerf(
        "onboard", "agent", "--drone", "d1", "--store", str(tmp_path / "store"), "--mavsdk", f"udpin://127.0.0.1:{vport}",
        "--sim-scene", SCENE, "--sim-truth", f"127.0.0.1:{tport}", "--downscale", "24", "--survey",
        str(tmp_path / "survey.json"), "--survey-speed", "4", "--trust", str(tmp_path / "ground1.pub"),
        "--geofence=-16,-16,0,16,16,14", "--listen", f"tcp/127.0.0.1:{zport}", "--no-multicast-scouting",
        name=name)


def vehicle_and_agent(procs, tmp_path, survey_poses):
    """A sim vehicle and an agent (own processes) that will fly a survey of ``survey_poses``."""
    vport, tport, zport = udp_port(), udp_port(), free_port()
    (tmp_path / "ground1.pub").write_text(public_key_of(KEY).hex())
    save_poses(tmp_path / "survey.json",
               rectangle_survey((-7, -9), (7, 7), 7.0, (0, 0, 1.2), margin_m=2.0, n_poses=survey_poses))
    procs.flynerf("sim", "vehicle", "--port", str(vport), "--truth-port", str(tport), "--scene", SCENE, name="vehicle")
    return vport, tport, zport, start(procs, tmp_path, vport, tport, zport)


def plan_poses():
    return [CapturePose((10.0, 0.0, 4.0), -90.0, -15.0), CapturePose((10.0, 4.0, 6.0), -110.0, -20.0)]


@pytest.mark.timeout(240)
def test_survey_then_plans_refused_and_flown(procs, tmp_path):
    vport, tport, zport, agent = vehicle_and_agent(procs, tmp_path, survey_poses=4)
    with open_session(ZenohSettings.loopback(zport, listen=False)) as s, Ingest(s, tmp_path / "ground") as ing:
        def st():
            assert agent.poll() is None, agent.log_path.read_text(errors="replace")[-2000:]
            return ing.statuses.get("d1")

        wait_for(lambda: st() and st().state == "waiting_plan", 120, "the survey to end")
        assert st().flight_id == "survey" and st().last_seq == 3
        wait_for(lambda: ing.total_frames() == 4 and not ing.missing(), 10, "the survey's frames")
        wait_for(lambda: "d1" in ing.telemetry and not ing.telemetry["d1"].armed, 5, "telemetry: landed")

        def ask(plan):
            return send_plan(s, plan, timeout_s=10)

        good = make_plan("d1", "plan1", 1, "ground1", plan_poses(), 3.0, key=KEY)
        cases = {
            "unsigned": dataclasses.replace(good, signature=None),
            "bad signature": make_plan("d1", "plan1", 1, "ground1", plan_poses(), 3.0, key=Ed25519PrivateKey.generate()),
            "unknown station": make_plan("d1", "plan1", 1, "other", plan_poses(), 3.0, key=KEY),
            "stale": make_plan("d1", "plan1", 1, "ground1", plan_poses(), 3.0, key=KEY, issued_at_s=time.time() - 900),
            "outside the geofence": make_plan("d1", "plan1", 1, "ground1",
                                              [CapturePose((30.0, 0.0, 4.0), 0.0, 0.0)], 3.0, key=KEY),
            "too low": make_plan("d1", "plan1", 1, "ground1", [CapturePose((10.0, 0.0, 0.2), 0.0, 0.0)], 3.0, key=KEY),
            # back and forth across the geofence: about 4 km, more than the battery holds
            "over the battery": make_plan("d1", "plan1", 1, "ground1",
                                          [CapturePose((15.0 * (-1) ** i, 0.0, 5.0), 0.0, 0.0) for i in range(140)],
                                          3.0, key=KEY),
        }
        for why, plan in cases.items():
            r = ask(plan)
            assert not r.accepted and r.reason.startswith(why), (why, r.reason)
        # a forged plan: a signed one whose poses were changed afterwards
        forged = dataclasses.replace(good, poses=(CapturePose((0.0, 0.0, 2.0), 0.0, 0.0),))
        assert ask(forged).reason.startswith("bad signature")
        r = ask(good)
        assert r.accepted, r.reason
        assert ask(make_plan("d1", "plan2", 2, "ground1", plan_poses(), 3.0, key=KEY)).reason.startswith("busy")
        wait_for(lambda: st().flight_id == "plan1" and st().state == "waiting_plan", 90, "the plan flight")
        assert ask(good).reason.startswith("replayed")
        wait_for(lambda: ing.total_frames() == 6 and not ing.missing(), 10, "the plan's frames")
        meta = json.loads((tmp_path / "ground" / "d1" / "plan1" / "transforms.json").read_text())
        pos = np.array([f["transform_matrix"] for f in meta["frames"]])[:, :3, 3]
        assert np.allclose(pos, [p.position_m for p in plan_poses()], atol=0.35)
    assert agent.poll() is None


@pytest.mark.timeout(240)
def test_agent_killed_mid_flight_restarts_lands_and_keeps_frames(procs, tmp_path):
    vport, tport, zport, agent = vehicle_and_agent(procs, tmp_path, survey_poses=8)
    wait_for(lambda: CaptureStore(tmp_path / "store").count("survey") >= 3, 120, "three survey frames")
    os.kill(agent.pid, signal.SIGKILL)
    agent.wait(timeout=10)
    store = CaptureStore(tmp_path / "store")
    assert store.count("survey") < 8  # killed in flight
    kept = {seq: store.get("survey", seq) for seq in store.seqs("survey")}
    t_restart = time.monotonic()
    agent2 = start(procs, tmp_path, vport, tport, zport, name="agent2")
    with open_session(ZenohSettings.loopback(zport, listen=False)) as s, Ingest(s, tmp_path / "ground") as ing:
        wait_for(lambda: "recovering" in agent2.log_path.read_text(errors="replace") or
                 (ing.statuses.get("d1") and ing.statuses["d1"].state == "recovering"), 60, "recovery")
        wait_for(lambda: "d1" in ing.telemetry and not ing.telemetry["d1"].armed, 60, "the vehicle to land")
    landed_s = time.monotonic() - t_restart
    for seq, raw in kept.items():
        assert store.get("survey", seq) == raw  # nothing stored before the kill was lost or changed
    print("FAULT", json.dumps({"test": "agent SIGKILL mid-flight", "stored_before_kill": len(kept),
                               "intact_after_restart": len(kept), "restart_to_landed_s": round(landed_s, 1)}))
