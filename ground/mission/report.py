"""The mission report: one self-contained HTML file (figures embedded) and a JSON of every number.

The mission's own part: warnings about the flights, the input filter, the quality map with the
low regions and the flown paths, the point clouds and every stage's record. Extensions add
sections (in simulation: the held-out evaluation against ground truth, :mod:`flynerf.experiments`).
"""

from __future__ import annotations

import base64
import html
import io
import json
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # the report is written without a display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from plyfile import PlyData  # noqa: E402

from flynerf.ground.planner import LowRegions, OccupancyMap, Plan, QualityMap  # noqa: E402

from .datasets import captured_positions  # noqa: E402

__all__ = ["ReportSection", "write_report", "flight_warnings", "plt", "png", "img"]


@dataclass(frozen=True)
class ReportSection:
    """An extension's part of the report: numbers merged into report.json (the keys starting
    ``psnr_``, ``oracle_`` or ``far_error_`` also reach the mission's result line), and HTML."""

    numbers: dict = field(default_factory=dict)
    html: tuple[str, ...] = ()


def png(fig) -> str:
    """A matplotlib figure as a data URL (and closed)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def img(path: Path) -> str:
    """A PNG file as a data URL."""
    return "data:image/png;base64," + base64.b64encode(Path(path).read_bytes()).decode()


def _map_figure(out: Path, cfg) -> str:
    qm, f, route = QualityMap.load(out / "quality"), LowRegions.load(out), Plan.load(out)
    cands, probs, low, outlier = qm.candidates, qm.quality, f.low, f.outlier
    survey = captured_positions(out, cfg.drone_id, [cfg.survey_flight])
    occ = OccupancyMap.load(out)
    fig, ax = plt.subplots(figsize=(6.4, 6.0))
    top = occ.occupied.any(axis=2)
    ext = [occ.lo[0] - occ.cell_m / 2, occ.lo[0] + (top.shape[0] - 0.5) * occ.cell_m,
           occ.lo[1] - occ.cell_m / 2, occ.lo[1] + (top.shape[1] - 0.5) * occ.cell_m]
    ax.imshow(top.T, origin="lower", extent=ext, cmap="Greys", alpha=0.35)
    # the quality field seen from above: the worst probability in each column of candidates
    cols = {}
    for p, q in zip(cands.positions, probs):
        k = (round(p[0], 3), round(p[1], 3))
        cols[k] = min(cols.get(k, 1.0), q)
    xy = np.array(list(cols.keys()))
    sc = ax.scatter(xy[:, 0], xy[:, 1], c=list(cols.values()), cmap="RdYlGn", vmin=0, vmax=1, s=90, marker="s")
    fig.colorbar(sc, ax=ax, label="lowest predicted quality in the column")
    if low.any():
        ax.scatter(cands.positions[low, 0], cands.positions[low, 1], facecolors="none", edgecolors="k", s=160,
                   label="low-quality region")
    if outlier.any():
        ax.scatter(cands.positions[outlier, 0], cands.positions[outlier, 1], marker="x", c="purple", s=50,
                   label="abrupt change (disregarded)")
    ax.plot(survey[:, 0], survey[:, 1], "o-", c="#555", ms=3, lw=0.8, label="flight I (survey)")
    path = np.array([route.start] + [w.position_m for w in route.poses])
    ax.plot(path[:, 0], path[:, 1], "-", c="#d62728", lw=1.8, label="flight II (plan)")
    ax.scatter(path[1:, 0], path[1:, 1], c="#d62728", s=18, zorder=5)
    ax.scatter([path[0, 0]], [path[0, 1]], marker="*", c="k", s=120, label="start", zorder=6)
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3)
    ax.set_title("quality map, low-quality regions and flown paths (top-down)")
    return png(fig)



def _cloud_figure(out: Path) -> str:
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.6))
    for ax, name in zip(axes, ("I", "II")):
        path = out / f"pointcloud_{name}.ply"
        if not path.is_file():
            continue
        v = PlyData.read(str(path))["vertex"]
        p = np.stack([v["x"], v["y"], v["z"]], -1)
        c = np.stack([v["red"], v["green"], v["blue"]], -1) / 255.0
        k = np.random.default_rng(0).permutation(len(p))[:20000]
        order = k[np.argsort(p[k, 2])]
        ax.scatter(p[order, 0], p[order, 1], c=c[order], s=1.5)
        ax.set_aspect("equal")
        ax.set_title(f"point cloud, flight {name} ({len(p)} points, top-down)")
    return png(fig)


def flight_warnings(rec: dict) -> list[str]:
    """What a reader of the numbers must know about the flights: a flight the drone ended early
    (its message and the frames it brought), and a flight II with fewer captures than the plan,
    which the baselines then outnumber (they are given the plan's count, chosen before it flew)."""
    out = []
    for stage, name in (("flight_I", "the survey (flight I)"), ("flight_II", "flight II")):
        r = rec.get(stage) or {}
        if r.get("drone_state") == "aborted":
            out.append(f"{name} ended early on the drone after {r.get('frames')} frames: {r.get('drone_message')}")
    planned = (rec.get("plan") or {}).get("captures")
    got = (rec.get("flight_II") or {}).get("frames")
    if planned is not None and got is not None and got < planned:
        given = sorted({r["extra_images"] for k, r in rec.items() if k.startswith("baseline_") and "extra_images" in r})
        out.append(f"flight II brought {got} of the plan's {planned} captures"
                   + (f"; the baselines were given {'/'.join(map(str, given))} extra images, so flight II's leads over "
                      "them are not like for like" if given else ""))
    return out


def flight_figures(rec: dict) -> dict:
    """How the mission was flown: ``flights`` (1 when the drone held in the air for its plan),
    seconds from the survey's end to the plan accepted, hover seconds, landings before the plan
    and the battery left after the captures (None where a record predates them)."""
    f1, send, f2 = rec.get("flight_I", {}), rec.get("send", {}), rec.get("flight_II", {})
    held = send.get("drone_holding")
    gap = (round(send["accepted_at"] - f1["ended_at"], 1) if "accepted_at" in send and "ended_at" in f1 else None)
    return {"flights": None if held is None else 1 if held else 2, "survey_end_to_plan_s": gap,
            "landings_before_plan": None if held is None else 0 if held else 1,
            "hover_s": gap if held else 0.0 if held is not None else None, "battery_left_pct": f2.get("battery_pct")}


def write_report(out: Path, cfg, records: dict[str, dict], sections: list[ReportSection] = ()) -> dict:
    """``report.html`` and ``report.json`` in mission folder ``out`` from its artifacts and
    stage ``records``; returns the report's path and its key numbers (the result line)."""
    out = Path(out)
    rec = records
    numbers = {"scene": None, "seed": cfg.seed, "n_survey_images": rec["flight_I"]["frames"],
               "n_extra_images": rec["flight_II"]["frames"], **(ff := flight_figures(rec)), "stages": dict(rec)}
    body = [f"<h1>FlyNeRF mission report</h1><p>{html.escape(str(out.resolve()))}</p>"]
    warnings = flight_warnings(rec)
    if warnings:
        numbers["warnings"] = warnings
        body.append("<div style='border:2px solid #c00;padding:6px'><b>Warnings</b><ul>"
                    + "".join(f"<li>{html.escape(w)}</li>" for w in warnings) + "</ul></div>")
    for s in sections:
        numbers.update(s.numbers)
        body.extend(s.html)
    rows = []
    for name in ("I", "II") + tuple(k[len("baseline_"):] for k in rec if k.startswith("baseline_")):
        r = rec.get(f"train_{name}") or rec.get(f"baseline_{name}")
        if not r:
            continue
        rej = r.get("inputs_rejected", {})
        numbers[f"inputs_used_{name}"] = r.get("images")
        numbers[f"inputs_rejected_{name}"] = int(sum(rej.values()))
        why = ", ".join(f"{k}: {v}" for k, v in sorted(rej.items())) or "none"
        rows.append(f"<tr><td>{name}</td><td>{r.get('images')}</td><td>{r.get('steps')}</td><td>{sum(rej.values())}</td>"
                    f"<td>{html.escape(why)}</td></tr>")
    if rows:
        body.append("<h2>Input filter</h2><p>frames dropped before training (blurred: variance of the Laplacian "
                    "below a fraction of the training set's median; exposure: mean grey level or clipped pixels out of "
                    f"range){'' if cfg.input_filter else ' — the filter was off for this mission'}.</p><table border=1 "
                    "cellpadding=4><tr><th>model</th><th>images trained on</th><th>training steps</th><th>rejected</th>"
                    "<th>why</th></tr>"
                    + "".join(rows) + "</table>")
    qfile = out / "quality" / "quality.json"  # the weight the map was made with (the config's may leave it to the evaluator)
    w = json.loads(qfile.read_text()).get("coverage_weight", 0.0) if qfile.is_file() else (cfg.coverage_weight or 0.0)
    what = ("the evaluator's probability" if w == 0 else
            f"{1 - w:g} x the evaluator's probability + {w:g} x the view coverage (the fraction of the candidate's "
            "render that at least two of flight I's views saw)")
    body.append(f"<h2>Quality map and paths</h2><p>a candidate's quality: {what}; below {cfg.threshold:g} it is low."
                f"</p><img src='{_map_figure(out, cfg)}'>")
    body.append(f"<h2>Point clouds</h2><img src='{_cloud_figure(out)}'>")
    if ff["flights"] is not None:
        how = ("one flight: the drone held in the air after its survey and flew the plan on the same battery"
               if ff["flights"] == 1 else "two flights: the drone landed after its survey and took off again for the plan")
        hover = f", hovering {ff['hover_s']} s" if ff["flights"] == 1 else ""
        f1 = rec.get("flight_I") or {}
        grown, steps = f1.get("trained_during_survey") or {}, (rec.get("train_I") or {}).get("steps")
        early = ""
        if f1.get("plan_model") == "I_plan":
            start = f"started on {grown['started_on']} of its {grown.get('images')} frames, " if grown.get("started_on") else ""
            early = (f"; the plan came from the NeRF grown during the survey ({start}{grown.get('steps')} steps at its end), "
                     + (f"which went on to flight I's {steps} steps" if grown.get("resumed") else
                        f"and flight I's NeRF trained anew on the whole survey ({steps} steps)")
                     + " while the drone flew the plan")
        grown_II = (rec.get("flight_II") or {}).get("trained_during_flight") or {}
        if grown_II.get("steps"):
            early += (f"; flight II's NeRF grew from flight I's while the drone flew the plan (started on "
                      f"{grown_II['started_on']} captures, {grown_II['steps']} of its {(rec.get('train_II') or {}).get('steps')} "
                      "steps done at the landing)")
        body.append(f"<h2>Flights</h2><p>{how}; survey end to plan accepted {ff['survey_end_to_plan_s']} s{hover}"
                    f"{early}; battery after the captures {ff['battery_left_pct']}%.</p>")
    body.append("<h2>Stages</h2><pre>" + html.escape(json.dumps(rec, indent=1)) + "</pre>")
    page = ("<!doctype html><html><head><meta charset='utf-8'><title>FlyNeRF mission report</title>"
            "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}td{vertical-align:top;font-size:12px}"
            "</style></head><body>" + "".join(body) + "</body></html>")
    (out / "report.html").write_text(page)
    (out / "report.json").write_text(json.dumps(numbers, indent=1))
    keys = [k for k in numbers if k.startswith(("psnr_", "inputs_", "oracle_", "far_error_"))]
    keys += ["n_survey_images", "n_extra_images", "scene", "seed", "flights", "survey_end_to_plan_s",
             "landings_before_plan", "hover_s", "battery_left_pct"] + (["warnings"] if warnings else [])
    return {"report": str(out / "report.html"), **{k: numbers[k] for k in keys}}
