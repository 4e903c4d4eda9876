"""The long-running ground station (`flynerf ground run`) serving two drones from one config:
drone1 (sim vehicle + onboard agent, separate processes, real MAVSDK and Zenoh) goes through
its whole mission while drone2, never heard from, waits without holding anything up; the
station's status file and per-drone logs say so; SIGTERM stops it cleanly. On the way the
station is SIGKILLed once the drone has accepted its plan, and the plan stage's record is
removed (what a kill between the drone's accept and the record leaves on disk): restarted, it
does not send the plan again and the mission finishes."""

import json
import os
import signal

import json5
import pytest

from flynerf.shared.signing import new_keypair
from flynerf.shared.survey import save_poses
from flynerf.sim.dataset import survey_poses
from flynerf.sim.world import get_scene

from ..conftest import free_port, wait_for


def _csv(v):
    return ",".join(f"{float(x):g}" for x in v)


@pytest.mark.timeout(400)
def test_station_serves_one_drone_through_its_mission_while_another_waits(procs, tmp_path):
    scene = get_scene("courtyard")
    lo, hi = scene.flight_volume_array()
    blo, bhi = scene.bounds_array()
    key, pub = tmp_path / "station-a.key", tmp_path / "station-a.pub"
    new_keypair(key, pub)
    survey = save_poses(tmp_path / "survey.json", survey_poses(scene, 12))
    vport, tport, zport = free_port(), free_port(), free_port()
    procs.flynerf("sim", "vehicle", "--port", str(vport), "--truth-port", str(tport), "--scene", "courtyard",
                  f"--start={lo[0] + 2:g},{lo[1] + 2:g}", name="vehicle")
    agent = procs.flynerf("onboard", "agent", "--drone", "drone1", "--store", str(tmp_path / "store"), "--mavsdk",
                  f"udpin://127.0.0.1:{vport}", "--sim-scene", "courtyard", "--sim-truth", f"127.0.0.1:{tport}",
                  "--downscale", "24", "--survey", str(survey), "--survey-speed", "5", "--station", "station-a",
                  "--trust", str(pub), f"--geofence={_csv(lo)},{_csv(hi)}", "--listen", f"tcp/127.0.0.1:{zport}",
                  "--no-multicast-scouting", name="agent")
    out = tmp_path / "station"
    tiny = {"train_s_I": 12, "train_s_II": 6, "candidate_increment_m": 8.0, "max_extra": 4}
    cfg = {"station_id": "station-a", "out": str(out), "plan_key": str(key),
           "zenoh": {"connect": [f"tcp/127.0.0.1:{zport}"], "multicast_scouting": False},
           "drones": [{"id": "drone1", "quality": "quick", "geofence": [*lo, *hi], "roi": [*blo, *bhi],
                       "look_at": list(scene.look_at), "set": tiny},
                      {"id": "drone2", "quality": "quick", "geofence": [*lo, *hi], "set": tiny}]}
    (tmp_path / "station.json5").write_text(json5.dumps(cfg))
    st = procs.flynerf("ground", "run", "--config", str(tmp_path / "station.json5"), name="station")

    def status():
        p = out / "station.json"
        return json.loads(p.read_text()) if p.is_file() else None

    wait_for(lambda: (s := status()) and "send" in s["drones"]["drone1"]["stages_done"], 300,
             "the drone to accept drone1's plan", poll_s=0.2)
    os.kill(st.pid, signal.SIGKILL)
    st.wait(timeout=10)
    (out / "drone1" / "stages" / "send.json").unlink()  # the kill came before the record
    st = procs.flynerf("ground", "run", "--config", str(tmp_path / "station.json5"), name="station2")

    done = wait_for(lambda: (s := status()) and s["drones"]["drone1"]["state"] in ("done", "failed") and s,
                    360, "drone1's mission to end", poll_s=1)
    log = st.log_path.read_text(errors="replace")
    assert done["drones"]["drone1"]["state"] == "done", log[-3000:]
    d1, d2 = done["drones"]["drone1"], done["drones"]["drone2"]
    assert d1["frames"] >= 12 and d1["report"].endswith("report.html") and "send" in d1["stages_done"]
    assert d2["state"] == "running" and d2["stage"] == "flight_I" and d2["frames"] == 0 and d2["drone_state"] is None
    stages = json.loads((out / "drone1" / "report.json").read_text())["stages"]
    assert stages["send"]["accepted"] and stages["send"]["reason"].startswith("the drone took it already")
    assert stages["flight_II"]["frames"] == stages["plan"]["captures"] >= 1
    assert (out / "drone1" / "data" / "drone1" / "survey" / "transforms.json").is_file()
    d1log = (out / "logs" / "drone1.log").read_text()
    assert "[plan] done" in d1log and "mission done" in d1log and "the drone took plan plan1 already" in d1log
    assert agent.log_path.read_text().count("accepted:") == 1  # one plan, flown once
    assert d1["drone_link_errors"] == 0 and d1["ingest"]["rejected"] == 0, d1
    assert isinstance(json.loads((out / "plan_seq.json").read_text())["drone1"], int)  # the station's counter
    assert "waiting for flight survey" in (out / "logs" / "drone2.log").read_text()
    st.send_signal(signal.SIGTERM)
    wait_for(lambda: st.poll() is not None, 60, "the station to stop on SIGTERM", poll_s=0.2)
    assert st.returncode == 0, st.log_path.read_text(errors="replace")[-2000:]
    final = status()["drones"]
    assert final["drone1"]["state"] == "done" and final["drone2"]["state"] == "stopped"
    assert "station stopped" in (out / "logs" / "station.log").read_text()
