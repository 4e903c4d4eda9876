"""Fault: the ground station killed with SIGKILL mid-training and started again resumes from
its last checkpoint (same run folder, same command) and finishes the budget it was given."""

import json
import os
import signal

import pytest

from flynerf.shared.messages import Intrinsics
from flynerf.sim.dataset import eval_sphere_poses, render_dataset
from flynerf.sim.world import get_scene

from ..conftest import wait_for


@pytest.mark.timeout(240)
def test_training_killed_and_restarted_resumes(procs, tmp_path):
    scene = get_scene("pillars")
    render_dataset(scene, eval_sphere_poses(scene, 12), tmp_path / "ds", Intrinsics(64, 48, 50.0, 50.0, 32.0, 24.0))
    run = tmp_path / "run"
    cmd = ["train", str(tmp_path / "ds"), "--out", str(run), "--seconds", "30", "--checkpoint-every", "3", "--no-eval"]
    first = procs.flynerf(*cmd, name="train1")

    def step():
        try:
            return json.loads((run / "config.json").read_text())["step"]
        except (OSError, ValueError, KeyError):
            return 0

    wait_for(lambda: step() > 0 and json.loads((run / "config.json").read_text())["elapsed_s"] > 8, 120,
             "a checkpoint 8 s into training")
    os.kill(first.pid, signal.SIGKILL)
    first.wait(timeout=10)
    killed = json.loads((run / "config.json").read_text())
    assert killed["elapsed_s"] < 30
    second = procs.flynerf(*cmd, name="train2")
    assert second.wait(timeout=120) == 0, second.log_path.read_text()[-2000:]
    log = second.log_path.read_text()
    assert f"resuming {run} at step {killed['step']}" in log
    final = json.loads((run / "config.json").read_text())
    assert final["step"] > killed["step"] and final["elapsed_s"] >= 30
    info = json.loads([ln for ln in log.splitlines() if ln.startswith("{")][-1])
    assert info["steps"] == final["step"]
    print("FAULT", json.dumps({"test": "ground SIGKILL mid-training", "killed_at_step": killed["step"],
                               "killed_at_s": round(killed["elapsed_s"], 1), "resumed_from_step": killed["step"],
                               "final_step": final["step"], "final_s": round(final["elapsed_s"], 1)}))
