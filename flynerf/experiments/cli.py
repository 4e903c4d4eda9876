"""``flynerf experiment mission``: the ground mission in simulation, judged against the
simulated scene's ground truth (held-out evaluation, random / farthest-point / oracle arms);
``flynerf experiment compare``: several such missions judged on one held-out set."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from flynerf.ground.cli import add_mission_args, mission_config, run_mission
from flynerf.ground.mission import MissionConfig
from flynerf.ground.settings import SettingsError, parse_sets
from flynerf.sim.groundtruth import SimTruth

from .simmission import EXPERIMENT_PRESETS, ExperimentConfig, SimEvaluation, scene_place

__all__ = ["main"]

PROG = "flynerf experiment mission"


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="flynerf experiment", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("mission", help="the mission in a simulated scene, with the held-out evaluation and its arms")
    m.add_argument("--sim-scene", required=True, help="the simulated scene the drone flies (see 'flynerf sim scenes')")
    add_mission_args(m)
    c = sub.add_parser("compare", help="missions of one simulated scene, their NeRFs scored on one held-out set")
    c.add_argument("missions", nargs="+", type=Path, metavar="MISSION", help="a finished mission's folder (DEMO/mission)")
    c.add_argument("--min-distance", type=float, default=ExperimentConfig.eval_min_distance_m, metavar="M",
                   help="a common pose keeps this far from every pose any of the missions trained on")
    c.add_argument("--json", action="store_true", help="print one JSON line")
    a = p.parse_args(argv)
    if a.cmd == "compare":
        return _compare(a)
    try:
        truth = SimTruth(a.sim_scene)
    except KeyError as e:
        raise SystemExit(f"{PROG}: {e}") from None
    try:
        sets, esets = parse_sets(a.set, MissionConfig, ExperimentConfig)
        ecfg = dataclasses.replace(ExperimentConfig(), **{**EXPERIMENT_PRESETS.get(a.quality, {}), **esets})
    except (SettingsError, ValueError) as e:
        raise SystemExit(f"{PROG}: {e}") from None
    cfg = mission_config(a, sets, base=scene_place(truth), prog=PROG)
    return run_mission(a, cfg, extensions=(SimEvaluation(truth, ecfg),), prog=PROG)


def _compare(a) -> int:
    from .compare import compare_missions

    try:
        res = compare_missions(a.missions, a.min_distance, say=lambda line: print(line, file=sys.stderr, flush=True))
    except ValueError as e:
        raise SystemExit(f"flynerf experiment compare: {e}") from None
    if a.json:
        print(json.dumps(res))
    else:
        print(f"{res['poses']} common held-out poses of {res['scene']}")
        for name, r in res["runs"].items():
            print(f"  {name:32} 10% {r['psnr_q10']:7.3f}  25% {r['psnr_q25']:7.3f}  mean {r['psnr_mean']:7.3f} dB")
    return 0
