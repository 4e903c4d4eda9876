"""``flynerf experiment mission``: the ground mission in simulation, judged against the
simulated scene's ground truth (held-out evaluation, random / farthest-point / oracle arms)."""

from __future__ import annotations

import argparse
import dataclasses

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
    a = p.parse_args(argv)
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
