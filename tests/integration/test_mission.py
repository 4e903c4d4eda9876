"""The whole mission in loopback simulation, as the demo runs it (tiny settings): sim vehicle,
MAVSDK, onboard agent and ground mission in separate processes over Zenoh. It is flown as one
flight (the drone holds in the air after its survey and takes its plan there); the station
test flies the two-flight mission."""

import importlib.util
import json
import subprocess
import sys

import numpy as np
import pytest

from ..conftest import wait_for

TINY = ["--quality", "quick", "--survey-poses", "12", "--downscale", "24",
        "--set", "train_s_I=12", "--set", "train_s_II=6", "--set", "candidate_increment_m=8",
        "--set", "max_extra=4", "--set", "eval_poses=6", "--set", "candidate_eval_max=6",
        "--set", "oracle_baseline=true", "--set", "train_during_survey=true"]


@pytest.mark.timeout(420)
def test_demo_mission_end_to_end_then_rerun_skips(procs, tmp_path):
    out = tmp_path / "demo"
    live = tmp_path / "live.rrd"
    demo = procs.flynerf("demo", "--scene", "courtyard", "--out", str(out), "--json", "--rerun", str(live), "--flights", "1",
                         *TINY, name="demo")
    wait_for(lambda: demo.poll() is not None, 400, "the demo to finish", poll_s=1)
    log = demo.log_path.read_text(errors="replace")
    assert demo.returncode == 0, log[-3000:]
    result = json.loads([ln for ln in log.splitlines() if ln.startswith("{")][-1])
    for k in ("psnr_q25_I", "psnr_q10_I", "psnr_q05_I", "psnr_q25_II", "psnr_q10_II", "psnr_q05_II",
              "psnr_q10_random", "psnr_q10_farthest", "wall_s"):
        assert isinstance(result[k], float), k
    assert result["psnr_q10_rise"] == pytest.approx(result["psnr_q10_II"] - result["psnr_q10_I"], abs=2e-3)
    assert result["psnr_q10_lead_farthest"] == pytest.approx(result["psnr_q10_II"] - result["psnr_q10_farthest"], abs=2e-3)
    assert result["n_survey_images"] == 12 and 1 <= result["n_extra_images"] <= 4
    assert result["scene"] == "courtyard" and result["seed"] == 0
    # one flight: no landing between the survey and the captures, the figures of how it was flown
    assert result["flights"] == 1 and result["landings_before_plan"] == 0, result
    assert 0 < result["survey_end_to_plan_s"] == result["hover_s"] < 300 and 0 < result["battery_left_pct"] < 100
    grown = json.loads((out / "mission" / "report.json").read_text())["stages"]["flight_I"]["trained_during_survey"]
    assert grown["images"] == 12 and grown["grows"] >= 1 and grown["steps"] > 0, grown  # flight I's NeRF grew with the survey
    assert 6 <= grown["started_on"] < 12, grown  # from the survey's second half (survey_start_share 0.5)
    # the plan came from that NeRF as it stood at the survey's end; flight I's NeRF went on from it after the send,
    # its learning-rate decay started again over the steps left
    rec = json.loads((out / "mission" / "report.json").read_text())["stages"]
    order = list(rec)
    assert order.index("send") < order.index("train_I") < order.index("flight_II"), order
    snap = json.loads((out / "mission" / "runs" / "I_plan" / "config.json").read_text())
    final = json.loads((out / "mission" / "runs" / "I" / "config.json").read_text())
    assert snap["step"] == grown["steps"] and final["step"] == rec["train_I"]["steps"], (snap["step"], final["step"])
    assert rec["flight_I"]["plan_model"] == "I_plan" and grown["resumed"] and f"resuming I at step {grown['steps']}" in log
    assert snap["decay_from"] == grown["steps"] == final["decay_from"] < final["step"], (snap, final)
    agent_log = (out / "logs" / "agent.log").read_text()
    assert agent_log.count("state takeoff") == 1 and "state holding" in agent_log
    m = out / "mission"
    stages = json.loads((m / "report.json").read_text())["stages"]
    assert stages["send"]["accepted"] and stages["send"]["signed"]
    assert stages["flight_II"]["frames"] == stages["plan"]["captures"] == result["n_extra_images"]
    assert stages["baseline_random"]["extra_images"] == stages["baseline_farthest"]["extra_images"] == result["n_extra_images"]
    # the first arm to train (random, while the drone flies) sets the step budget of the rest
    steps = {k: stages[k]["steps"] for k in ("baseline_random", "train_II", "baseline_farthest", "baseline_oracle")}
    assert steps["baseline_random"] > 0 and len(set(steps.values())) == 1, steps
    # the oracle arm: the same selection from the true map, at most as many extra images
    assert 0 <= stages["baseline_oracle"]["extra_images"] <= result["n_extra_images"]
    assert isinstance(result["psnr_q10_oracle"], float) and -1 <= result["oracle_map_spearman_psnr"] <= 1
    oracle = json.loads((m / "quality" / "oracle.json").read_text())["candidates"]
    assert len(oracle) == stages["quality"]["scored"] and all(0 < r["quality"] < 1 for r in oracle)
    page = (m / "report.html").read_text()
    assert page.count("data:image/png;base64,") >= 5 and "Table II" in page and "Input filter" in page and "by altitude" in page
    # where the worst held-out views go wrong (sky and far background against the rest), every arm
    far = json.loads((m / "report.json").read_text())["heldout_worst10_far_error"]
    assert set(far) == {"I", "II", "random", "farthest", "oracle"} and "Where the worst views go wrong" in page
    assert all(v["n"] >= 1 and 0 <= v["far_error"] <= 1 and 0 <= v["far_pixels"] <= 1 for v in far.values()), far
    assert result["far_error_worst10_II"] == far["II"]["far_error"]
    heldout = json.loads((m / "eval" / "heldout_poses.json").read_text())["poses"]
    assert np.load(m / "eval" / "gt_heldout_depth.npy").shape[0] == len(heldout)
    assert result["inputs_used_I"] + result["inputs_rejected_I"] == 12 and isinstance(result["inputs_rejected_II"], int)
    qgc = json.loads((m / "plan.plan").read_text())
    assert qgc["fileType"] == "Plan" and qgc["mission"]["items"][0]["command"] == 22
    # anchored where the vehicle's telemetry puts the world origin (the sim vehicle's home)
    assert np.allclose(qgc["mission"]["plannedHomePosition"], [47.397742, 8.545594, 488.0], atol=[1e-6, 1e-6, 0.3])
    for name in ("pointcloud_I.ply", "pointcloud_II.ply"):
        assert (m / name).read_bytes().startswith(b"ply")
    # the live view (Rerun): both flights' frames, the quality field, the plan, the reconstructions
    if importlib.util.find_spec("rerun") is not None:
        r = subprocess.run([sys.executable, "-m", "rerun", "rrd", "print", str(live)], capture_output=True, text=True,
                           timeout=60)
        for e in ("/world/drone1/survey/camera/image", "/world/drone1/plan1/camera/image", "/world/quality/probability",
                  "/world/plan/route", "/world/reconstruction/I", "/world/reconstruction/II"):
            assert e in r.stdout, (e, r.stdout[-2000:], r.stderr[-1000:])
    # a rerun on the same folder skips every stage (no drone is needed for that)
    r = subprocess.run([sys.executable, "-m", "flynerf", "experiment", "mission", "--out", str(m), "--sim-scene",
                        "courtyard", "--quality", "quick", "--set", "oracle_baseline=true", "--json",
                        "--no-multicast-scouting"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.count("done before, skipped") == len(list((m / "stages").glob("*.json")))
