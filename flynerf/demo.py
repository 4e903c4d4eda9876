"""``flynerf demo``: the whole mission in loopback simulation, in one flight or two.

Three processes talk as they would in the field: the simulated vehicle (MAVLink on loopback
UDP, with a truth channel for the simulated camera), the onboard agent (the real MAVSDK flies
the vehicle; it captures, stores and streams frames over Zenoh and flies signed plans), and
the ground station's mission (ingest, NeRF, candidates, evaluator, filter, plan, report).
A fresh plan-signing key is made for the run in ``OUT/keys`` (never in the repository).
The demo ends with the report's path and its key numbers; ``--json`` prints them as one line.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

# Each command imports what it runs inside itself (torch, onnxruntime, Zenoh, MAVSDK, the simulator):
# ``--help`` and every other command load none of it.

__all__ = ["main"]

SURVEY_POSES = {"quick": 28, "default": 40, "full": 60}


def _port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _csv(v) -> str:
    return ",".join(f"{float(x):g}" for x in v)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="flynerf demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="courtyard", help="simulated scene (see 'flynerf sim scenes')")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quality", default="default", choices=sorted(SURVEY_POSES), help="how much work")
    p.add_argument("--out", type=Path, default=None, help="folder for everything (default: demo-out/SCENE-sSEED-QUALITY)")
    p.add_argument("--downscale", type=float, default=12.0, help="sim camera: D435i 1920x1080 / this")
    p.add_argument("--survey-poses", type=int, default=None, help="survey poses (default by --quality)")
    p.add_argument("--flights", type=int, choices=(1, 2), default=1,
                   help="1 (default): the drone holds in the air after its survey and flies the plan on the same "
                        "battery; 2: it lands between (the paper's mission)")
    p.add_argument("--hold-for-plan", type=float, default=900.0, metavar="S",
                   help="with --flights 1: how long the drone hovers for its plan before it returns and lands")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="override a mission setting")
    p.add_argument("--evaluator", type=Path, default=None,
                   help="evaluator ONNX model (default: the shipped one), e.g. from 'flynerf evaluator ship --dest'")
    p.add_argument("--json", action="store_true", help="print one JSON line of results at the end")
    p.add_argument("--rerun", default=None, metavar="TARGET",
                   help="live view in Rerun: 'spawn', HOST:PORT of a viewer, or FILE.rrd (needs flynerf[rerun])")
    a = p.parse_args(argv)

    from flynerf.shared.signing import new_keypair
    from flynerf.shared.survey import save_poses
    from flynerf.sim.dataset import survey_poses
    from flynerf.sim.world import get_scene

    try:
        scene = get_scene(a.scene)
    except KeyError as e:
        raise SystemExit(f"flynerf demo: {e}") from None
    if a.evaluator is not None and not a.evaluator.is_file():
        raise SystemExit(f"flynerf demo: --evaluator {a.evaluator}: no such file")
    out = a.out or Path("demo-out") / f"{a.scene}-s{a.seed}-{a.quality}"
    out.mkdir(parents=True, exist_ok=True)
    (out / "keys").mkdir(exist_ok=True)
    key, pub = out / "keys" / "ground1.key", out / "keys" / "ground1.pub"
    if not key.is_file():
        new_keypair(key, pub)
    survey = save_poses(out / "survey.json", survey_poses(scene, a.survey_poses or SURVEY_POSES[a.quality]))
    lo, hi = scene.flight_volume_array()
    vport, tport, zport = _port(socket.SOCK_DGRAM), _port(socket.SOCK_DGRAM), _port()
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    logs = out / "logs"
    logs.mkdir(exist_ok=True)
    py = [sys.executable, "-m", "flynerf"]
    z = ["--no-multicast-scouting"]
    t0 = time.monotonic()
    procs = []

    def on_term(*_):
        raise SystemExit(143)  # unwinds through the finally below: every child is stopped

    signal.signal(signal.SIGTERM, on_term)

    def start(name, args):
        f = open(logs / f"{name}.log", "ab")
        pr = subprocess.Popen(py + args, stdout=f, stderr=subprocess.STDOUT, env=env)
        procs.append(pr)
        return pr

    try:
        # it stands in a corner of the flight volume, clear of the scene, and takes off from there
        start("vehicle", ["sim", "vehicle", "--port", str(vport), "--truth-port", str(tport), "--scene", a.scene,
                          "--seed", str(a.seed), f"--start={lo[0] + 2:g},{lo[1] + 2:g}"])
        start("agent", ["onboard", "agent", "--drone", "drone1", "--store", str(out / "drone-store"),
                        "--mavsdk", f"udpin://127.0.0.1:{vport}", "--sim-scene", a.scene,
                        "--sim-truth", f"127.0.0.1:{tport}", "--downscale", str(a.downscale), "--survey", str(survey), "--survey-speed", "5",
                        "--still", "0.1",  # photos in a hover: the same poses in every run of a seed
                        "--trust", str(pub), f"--geofence={_csv(lo)},{_csv(hi)}",
                        *(["--hold-for-plan", str(a.hold_for_plan)] if a.flights == 1 else []),
                        "--listen", f"tcp/127.0.0.1:{zport}", *z])
        sets = [x for s in a.set for x in ("--set", s)] + (["--rerun", a.rerun] if a.rerun else [])
        sets += ["--set", f"flights={a.flights}"]
        sets += ["--evaluator", str(a.evaluator.resolve())] if a.evaluator else []
        ground = subprocess.Popen(py + ["experiment", "mission", "--out", str(out / "mission"), "--sim-scene", a.scene,
                                        "--quality", a.quality, "--seed", str(a.seed), "--plan-key", str(key),
                                        "--connect", f"tcp/127.0.0.1:{zport}", *z, "--json", *sets],
                                  stdout=subprocess.PIPE, stderr=open(logs / "ground.log", "ab"), env=env, text=True)
        procs.append(ground)
        result = None
        for line in ground.stdout:
            line = line.rstrip()
            if line.startswith("{"):
                result = json.loads(line)
            else:
                print(f"[{time.monotonic() - t0:5.0f}s] {line}", file=sys.stderr, flush=True)
        ground.wait()
    finally:
        for pr in procs:
            if pr.poll() is None:
                pr.send_signal(signal.SIGTERM)
        for pr in procs:
            try:
                pr.wait(timeout=15)
            except subprocess.TimeoutExpired:
                pr.kill()
    if result is None:
        print(f"flynerf demo: the mission failed; see {logs}/ and {out / 'mission'}", file=sys.stderr)
        return 1
    result.pop("stage_s", None)
    result["wall_s"] = round(time.monotonic() - t0, 1)
    (out / "demo.json").write_text(json.dumps(result, indent=1))
    if a.json:
        print(json.dumps(result), flush=True)
    else:
        print(f"report: {result['report']}")
        for k in ("psnr_q25_I", "psnr_q10_I", "psnr_q05_I", "psnr_q25_II", "psnr_q10_II", "psnr_q05_II",
                  "psnr_q10_random", "psnr_q10_farthest", "psnr_q10_oracle", "psnr_q10_rise", "psnr_q10_lead_random",
                  "psnr_q10_lead_farthest", "psnr_q10_lead_oracle", "oracle_map_spearman_psnr",
                  "n_survey_images", "n_extra_images", "flights", "survey_end_to_plan_s", "landings_before_plan",
                  "hover_s", "battery_left_pct", "wall_s"):
            if k in result:
                print(f"  {k:24} {result[k]}")
        for w in result.get("warnings", []):
            print(f"  warning: {w}")
    return 0
