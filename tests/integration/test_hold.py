"""The drone holds and asks (one-flight mission): after its survey the agent hovers where the
survey ended and waits for a plan. A plan taken while hovering is flown from the air, with no
landing between survey and captures; no plan in time (the station's link cut mid-hover, or the
station killed mid-survey), or the station's plan refused (here: it does not fit the battery),
and the drone returns and lands, saying why in its status. Real processes: the sim vehicle, the
agent, the station, MAVSDK and Zenoh."""

import json
import os
import signal

import json5
import pytest

from flynerf.ground.ingest import Ingest
from flynerf.ground.plansend import make_plan, send_plan
from flynerf.shared.messages import CapturePose
from flynerf.shared.survey import rectangle_survey, save_poses
from flynerf.shared.zconfig import ZenohSettings, open_session
from flynerf.onboard.store import CaptureStore
from flynerf.shared.signing import new_keypair, public_key_of

from ..conftest import free_port, wait_for
from ..onboard.test_flight import udp_port
from .test_agent_service import KEY, SCENE


def _start(procs, tmp_path, hold_s, battery_pct=100.0, n_poses=3):
    vport, tport, zport = udp_port(), udp_port(), free_port()
    if not (tmp_path / "ground1.pub").is_file():
        (tmp_path / "ground1.pub").write_text(public_key_of(KEY).hex())
    save_poses(tmp_path / "survey.json", rectangle_survey((-7, -9), (7, 7), 7.0, (0, 0, 1.2), margin_m=2.0,
                                                          n_poses=n_poses))
    procs.flynerf("sim", "vehicle", "--port", str(vport), "--truth-port", str(tport), "--scene", SCENE,
                  "--battery-start", str(battery_pct), name="vehicle")
    agent = procs.flynerf(
        "onboard", "agent", "--drone", "d1", "--store", str(tmp_path / "store"), "--mavsdk", f"udpin://127.0.0.1:{vport}",
        "--sim-scene", SCENE, "--sim-truth", f"127.0.0.1:{tport}", "--downscale", "24", "--survey",
        str(tmp_path / "survey.json"), "--survey-speed", "4", "--trust", str(tmp_path / "ground1.pub"),
        "--geofence=-16,-16,0,16,16,14", "--hold-for-plan", str(hold_s), "--listen", f"tcp/127.0.0.1:{zport}",
        "--no-multicast-scouting", name="agent")
    return zport, agent


def _holding(ing, agent):
    def st():
        assert agent.poll() is None, agent.log_path.read_text(errors="replace")[-2000:]
        return ing.statuses.get("d1")

    wait_for(lambda: st() and st().state == "holding", 120, "the drone to hold after its survey")
    wait_for(lambda: "d1" in ing.telemetry and ing.telemetry["d1"].in_air, 10, "telemetry: in the air")
    return st


@pytest.mark.timeout(240)
def test_a_plan_taken_while_holding_is_flown_without_landing(procs, tmp_path):
    zport, agent = _start(procs, tmp_path, hold_s=60)
    poses = [CapturePose((8.0, y, 5.0), -90.0, -15.0) for y in (-3.0, 3.0)]
    with open_session(ZenohSettings.loopback(zport, listen=False)) as s, Ingest(s, tmp_path / "ground") as ing:
        st = _holding(ing, agent)
        assert st().flight_id == "survey" and "holding for a plan" in st().message and "of 60 s" in st().message
        wait_for(lambda: ing.frames("d1", "survey") == 3 and not ing.missing(), 20, "the survey's frames")
        r = send_plan(s, make_plan("d1", "plan1", 1, "ground1", poses, 3.0, key=KEY), timeout_s=10)
        assert r.accepted, r.reason
        wait_for(lambda: st().flight_id == "plan1" and st().state == "waiting_plan", 90, "the plan flight")
        wait_for(lambda: ing.frames("d1", "plan1") == 2 and not ing.missing(), 20, "the plan's frames")
        wait_for(lambda: not ing.telemetry["d1"].armed, 30, "telemetry: landed and disarmed")
    states = [ln.split("state ", 1)[1].split(":")[0] for ln in agent.log_path.read_text().splitlines()
              if "flynerf.onboard.agent INFO state " in ln]
    i = states.index("holding")
    assert states.count("takeoff") == 1 and "landing" not in states[:i + 1], states  # one take-off, no landing before the plan
    assert states[i + 1:] == ["capturing", "landing", "done", "waiting_plan"], states
    print("FAULT", json.dumps({"test": "plan taken while holding", "take_offs": 1, "landings_before_plan": 0,
                               "plan_frames": 2, "final": "landed, disarmed"}))


@pytest.mark.timeout(240)
def test_a_plan_that_does_not_fit_the_battery_ends_the_hold_and_the_drone_lands(procs, tmp_path):
    zport, agent = _start(procs, tmp_path, hold_s=60, battery_pct=32.0)
    far = [CapturePose((14.0 * (-1) ** i, 0.0, 5.0), 0.0, 0.0) for i in range(20)]  # ~540 m: more than 7% holds
    with open_session(ZenohSettings.loopback(zport, listen=False)) as s, Ingest(s, tmp_path / "ground") as ing:
        st = _holding(ing, agent)
        r = send_plan(s, make_plan("d1", "plan1", 1, "ground1", far, 3.0, key=KEY), timeout_s=10)
        assert not r.accepted and r.reason.startswith("over the battery"), r.reason
        wait_for(lambda: st().state == "waiting_plan" and "returned and landed" in st().message, 90,
                 "the drone to return and land")
        assert st().message.startswith("the plan was refused (over the battery")
        wait_for(lambda: not ing.telemetry["d1"].armed, 10, "telemetry: disarmed")
        battery = ing.telemetry["d1"].battery_pct
    print("FAULT", json.dumps({"test": "plan over the battery while holding", "reply": r.reason[:60],
                               "decision": "returned and landed", "battery_left_pct": round(battery, 1)}))


@pytest.mark.timeout(240)
def test_the_link_cut_while_holding_and_the_drone_returns_and_lands_on_its_own(procs, tmp_path):
    """No plan in time, whether the station stopped or its link is gone: the wait runs out on
    the drone's own clock, it returns and lands, and says so once the link is back."""
    from .test_link_cut import Relay

    zport, agent = _start(procs, tmp_path, hold_s=20)
    relay_port = free_port()
    relay = Relay(relay_port, zport)
    try:
        with open_session(ZenohSettings.loopback(relay_port, listen=False)) as s, Ingest(s, tmp_path / "ground") as ing:
            st = _holding(ing, agent)
            relay.cut()  # the station's link gone mid-hover: nothing crosses, new connections refused
            log = agent.log_path
            wait_for(lambda: "no plan within 20 s: returned and landed" in log.read_text(errors="replace"), 90,
                     "the drone to give up on its own and land", poll_s=0.5)
            relay.restore()
            wait_for(lambda: st().state == "waiting_plan" and st().message == "no plan within 20 s: returned and landed",
                     60, "the drone's status once the link is back")
            wait_for(lambda: not ing.telemetry["d1"].armed and not ing.telemetry["d1"].in_air, 20, "telemetry: landed")
            mode = ing.telemetry["d1"].flight_mode
    finally:
        relay.close()
    assert mode == "HOLD", mode  # landed and disarmed
    print("FAULT", json.dumps({"test": "link cut while holding", "hold_s": 20, "decision": "returned and landed",
                               "final_mode": mode}))


@pytest.mark.timeout(300)
def test_the_station_killed_mid_survey_and_the_drone_returns_when_its_wait_runs_out(procs, tmp_path):
    """The one-flight station (``flynerf ground run``, flights 1) SIGKILLed while the survey
    streams: the drone flies the rest of its survey (every frame kept on board), holds, and when
    no plan has come in its wait it returns and lands on its own."""
    from flynerf.sim.world import get_scene

    key = tmp_path / "ground1.key"
    new_keypair(key, tmp_path / "ground1.pub")
    n = 8
    zport, agent = _start(procs, tmp_path, hold_s=20, n_poses=n)
    blo, bhi = get_scene(SCENE).bounds_array()
    out = tmp_path / "station"
    cfg = {"station_id": "ground1", "out": str(out), "plan_key": str(key),
           "zenoh": {"connect": [f"tcp/127.0.0.1:{zport}"], "multicast_scouting": False},
           "drones": [{"id": "d1", "quality": "quick", "geofence": [-16, -16, 0, 16, 16, 14], "roi": [*blo, *bhi],
                       "set": {"flights": 1, "train_s_I": 12, "train_s_II": 6, "max_extra": 4}}]}
    (tmp_path / "station.json5").write_text(json5.dumps(cfg))
    station = procs.flynerf("ground", "run", "--config", str(tmp_path / "station.json5"), name="station")

    def frames():
        p = out / "station.json"
        return json.loads(p.read_text())["drones"]["d1"]["frames"] if p.is_file() else 0

    wait_for(lambda: frames() >= 2, 120, "the station to take the survey's first frames", poll_s=0.2)
    os.kill(station.pid, signal.SIGKILL)
    station.wait(timeout=10)
    heard = frames()
    assert heard < n, "the survey was over before the kill: the test proves nothing"
    log = agent.log_path
    wait_for(lambda: "no plan within 20 s: returned and landed" in log.read_text(errors="replace"), 150,
             "the drone to hold, give up on its own and land", poll_s=0.5)
    states = [ln.split("state ", 1)[1].split(":")[0] for ln in log.read_text().splitlines()
              if "flynerf.onboard.agent INFO state " in ln]
    assert "holding" in states and "landing" not in states[:states.index("holding")], states  # flew the survey out
    assert CaptureStore(tmp_path / "store").count("survey") == n  # every frame kept on board
    with open_session(ZenohSettings.loopback(zport, listen=False)) as s, Ingest(s, tmp_path / "ground") as ing:
        wait_for(lambda: (st := ing.statuses.get("d1")) and st.state == "waiting_plan", 30, "the drone's status")
        assert ing.statuses["d1"].message == "no plan within 20 s: returned and landed"
        wait_for(lambda: "d1" in ing.telemetry and not ing.telemetry["d1"].armed and not ing.telemetry["d1"].in_air,
                 20, "telemetry: landed and disarmed")
        mode = ing.telemetry["d1"].flight_mode
    assert mode == "HOLD", mode  # the vehicle's own mode once it has landed and disarmed
    print("FAULT", json.dumps({"test": "station SIGKILL mid-survey", "frames_heard_before_kill": heard,
                               "survey_frames_on_board": n, "decision": "returned and landed", "final_mode": mode}))


@pytest.mark.timeout(360)
def test_the_one_flight_station_grows_flight_II_from_the_captures_as_they_arrive(procs, tmp_path):
    """The one-flight station's whole mission: the plan taken in the air, and flight II's NeRF
    started from flight I's while the drone still flies the captures (no comparison arm here, so
    nothing trains on all its captures at once); once the drone is down, train_II goes on from
    that run to the step budget, its decay started again."""
    from flynerf.sim.world import get_scene

    key = tmp_path / "ground1.key"
    new_keypair(key, tmp_path / "ground1.pub")
    zport, agent = _start(procs, tmp_path, hold_s=120, n_poses=8)
    blo, bhi = get_scene(SCENE).bounds_array()
    out = tmp_path / "station"
    budget = {"steps_I": 60, "train_s_I": 60, "steps_II": 40, "train_s_II": 120}
    cfg = {"station_id": "ground1", "out": str(out), "plan_key": str(key),
           "zenoh": {"connect": [f"tcp/127.0.0.1:{zport}"], "multicast_scouting": False},
           "drones": [{"id": "d1", "quality": "quick", "geofence": [-16, -16, 0, 16, 16, 14], "roi": [*blo, *bhi],
                       "set": {"flights": 1, "max_extra": 4, "candidate_increment_m": 8.0, "speed_mps": 3.0,
                               **budget}}]}
    (tmp_path / "station.json5").write_text(json5.dumps(cfg))
    station = procs.flynerf("ground", "run", "--config", str(tmp_path / "station.json5"), name="station")

    def status():
        p = out / "station.json"
        return json.loads(p.read_text())["drones"]["d1"] if p.is_file() else None

    done = wait_for(lambda: (s := status()) and s["state"] in ("done", "failed") and s, 300, "the mission to end",
                    poll_s=1)
    assert done["state"] == "done", (out / "logs" / "d1.log").read_text(errors="replace")[-3000:]
    report = json.loads((out / "d1" / "report.json").read_text())
    assert report["flights"] == 1 and report["landings_before_plan"] == 0, report
    rec = report["stages"]
    grown, captures = rec["flight_II"]["trained_during_flight"], rec["plan"]["captures"]
    assert rec["flight_II"]["frames"] == captures >= 2, rec["flight_II"]
    # it started before the last capture came in, took the later ones as they came, and trained in the air
    assert 1 <= grown["started_on"] < captures and grown["grows"] >= 1 and grown["steps"] > 0, grown
    assert grown["steps"] <= 0.85 * budget["steps_II"] + 1, grown  # captures_share of the budget, at most
    assert grown["images"] == rec["train_II"]["images"] == report["inputs_used_II"], (grown, rec["train_II"])
    final = json.loads((out / "d1" / "runs" / "II" / "config.json").read_text())
    assert final["step"] == rec["train_II"]["steps"] == budget["steps_II"] and final["decay_from"] == grown["steps"]
    log = (out / "logs" / "d1.log").read_text()
    assert f"resuming II at step {grown['steps']}" in log, log[-2000:]
    assert "flight II's NeRF grew from flight I's while the drone flew the plan" in (out / "d1" / "report.html").read_text()
    states = [ln.split("state ", 1)[1].split(":")[0] for ln in agent.log_path.read_text().splitlines()
              if "flynerf.onboard.agent INFO state " in ln]
    assert states.count("takeoff") == 1 and "landing" not in states[:states.index("capturing")], states
    station.send_signal(signal.SIGTERM)
    wait_for(lambda: station.poll() is not None, 60, "the station to stop on SIGTERM", poll_s=0.2)
