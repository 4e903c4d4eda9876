"""``flynerf bench mission``: the adaptive loop judged on a panel of missions, not one seed.

Every (scene, seed) of the panel is one ``flynerf demo`` in ``OUT/SCENE-sSEED`` (with the oracle
arm unless ``--no-oracle``); a mission whose ``demo.json`` is there is not flown again, so a
panel stopped anywhere goes on where it was. Per mission: flight II's rise at the held-out
10% PSNR quantile and its lead there over the random and farthest-point arms (and the
oracle's over farthest point). Over the panel: the minimum rise, the mean leads, the paired
95% confidence interval (Student's t) of the lead over farthest point, and the oracle share —
the mean lead over farthest point the plan gets, over the oracle's. A benchmark: nine default
missions take over an hour on two cores. The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

__all__ = ["main", "panel_figures", "mission_row"]


def mission_row(result: dict) -> dict:
    """A mission's figures from its ``demo.json``."""
    row = {"scene": result.get("scene"), "seed": result.get("seed"), "flights": result.get("flights"),
           "rise_db": result["psnr_q10_rise"], "lead_random_db": result["psnr_q10_lead_random"],
           "lead_farthest_db": result["psnr_q10_lead_farthest"], "wall_s": result.get("wall_s")}
    if "psnr_q10_oracle" in result:
        row["oracle_lead_farthest_db"] = round(result["psnr_q10_oracle"] - result["psnr_q10_farthest"], 3)
    return row


def _ci95(x) -> list[float] | None:
    from scipy.stats import t

    x = np.asarray(x, float)
    if len(x) < 2:
        return None
    half = float(t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x)))
    return [round(float(x.mean()) - half, 3), round(float(x.mean()) + half, 3)]


def panel_figures(rows: list[dict]) -> dict:
    """The panel's figures over its missions' rows (:func:`mission_row`)."""
    if not rows:
        raise ValueError("no missions to judge")
    lead_f = [r["lead_farthest_db"] for r in rows]
    out = {"missions": len(rows), "min_rise_db": round(min(r["rise_db"] for r in rows), 3),
           "mean_rise_db": round(float(np.mean([r["rise_db"] for r in rows])), 3),
           "mean_lead_random_db": round(float(np.mean([r["lead_random_db"] for r in rows])), 3),
           "mean_lead_farthest_db": round(float(np.mean(lead_f)), 3), "ci95_lead_farthest_db": _ci95(lead_f),
           "ci95_lead_random_db": _ci95([r["lead_random_db"] for r in rows])}
    oracle = [r["oracle_lead_farthest_db"] for r in rows if "oracle_lead_farthest_db" in r]
    if len(oracle) == len(rows):
        mean_oracle = float(np.mean(oracle))
        out["mean_oracle_lead_farthest_db"] = round(mean_oracle, 3)
        # the share of what a perfect quality map would add over farthest point that the plan adds (None when the
        # oracle adds nothing: no share of nothing)
        out["oracle_share"] = round(float(np.mean(lead_f)) / mean_oracle, 3) if mean_oracle > 0 else None
    else:
        out["oracle_share"] = None
    return out


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="flynerf bench mission", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", default="courtyard,tower_yard,monument", help="comma-separated simulated scenes")
    p.add_argument("--seeds", default="0,1,2", help="comma-separated scene seeds")
    p.add_argument("--out", type=Path, required=True, help="the panel's folder (one mission folder each; resumable)")
    p.add_argument("--quality", default="default", choices=("quick", "default", "full"))
    p.add_argument("--flights", type=int, choices=(1, 2), default=1,
                   help="1: the plan flown on the survey's battery (the demo's default); 2: land between (the paper's)")
    p.add_argument("--no-oracle", action="store_true", help="no oracle arm (then no oracle share)")
    p.add_argument("--evaluator", type=Path, default=None, help="evaluator ONNX model (default: the shipped one)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="a mission setting, every mission")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    try:
        scenes = [s for s in a.scenes.split(",") if s]
        seeds = [int(s) for s in a.seeds.split(",") if s]
    except ValueError:
        raise SystemExit(f"flynerf bench mission: --seeds takes whole numbers, got {a.seeds!r}") from None
    if not scenes or not seeds:
        raise SystemExit("flynerf bench mission: at least one scene and one seed")
    from flynerf.sim.world import scene_names

    unknown = [s for s in scenes if s not in scene_names()]
    if unknown:
        raise SystemExit(f"flynerf bench mission: unknown scenes {unknown} (see 'flynerf sim scenes')")
    a.out.mkdir(parents=True, exist_ok=True)
    for scene in scenes:  # before anything flies: a panel is one number of flights
        for seed in seeds:
            done = a.out / f"{scene}-s{seed}" / "demo.json"
            flown = json.loads(done.read_text()).get("flights") if done.is_file() else None
            if flown not in (None, a.flights):
                raise SystemExit(f"flynerf bench mission: {done.parent} was flown in {flown} flight(s), this panel "
                                 f"asks for {a.flights}: give another --out, or --flights {flown}")
    rows, failed = [], []
    for scene in scenes:
        for seed in seeds:
            here = a.out / f"{scene}-s{seed}"
            done = here / "demo.json"
            if not done.is_file():
                cmd = [sys.executable, "-m", "flynerf", "demo", "--scene", scene, "--seed", str(seed), "--quality",
                       a.quality, "--flights", str(a.flights), "--out", str(here), "--json"]
                cmd += [] if a.no_oracle else ["--set", "oracle_baseline=true"]
                cmd += [x for s in a.set for x in ("--set", s)]
                cmd += ["--evaluator", str(a.evaluator)] if a.evaluator else []
                print(f"mission {scene} s{seed}: flying ({here})", file=sys.stderr, flush=True)
                with open(a.out / f"{scene}-s{seed}.log", "w") as log:
                    rc = subprocess.call(cmd, stdout=log, stderr=subprocess.STDOUT)
                if rc != 0 or not done.is_file():
                    failed.append({"scene": scene, "seed": seed, "log": str(a.out / f"{scene}-s{seed}.log")})
                    continue
            row = mission_row(json.loads(done.read_text()))
            rows.append(row)
            print(json.dumps(row) if a.json else f"{scene} s{seed}: rise {row['rise_db']:+.2f} dB, lead over random "
                  f"{row['lead_random_db']:+.2f}, over farthest {row['lead_farthest_db']:+.2f}", flush=True)
    if not rows:
        raise SystemExit(f"flynerf bench mission: every mission failed: {failed}")
    out = {**panel_figures(rows), "failed": failed, "per_mission": rows}
    print(json.dumps(out) if a.json else json.dumps(out, indent=1), flush=True)
    return 0 if not failed else 1
