"""The mission report: one self-contained HTML file (figures embedded) and a JSON of every number.

Every figure is on the held-out evaluation poses (never captured by any flight); the same
figures at candidate poses are given beside them (flights I and II only). Without ground truth
(a real mission) the report holds the quality map, the plan and the exports.
"""

from __future__ import annotations

import base64
import html
import io
import json
from pathlib import Path

import numpy as np

from flynerf.ground.metrics import quantiles

__all__ = ["write_report", "summary_numbers", "by_altitude", "headline", "worst_far_error"]

COLOURS = {"I": "#888888", "II": "#d62728", "random": "#1f77b4", "farthest": "#2ca02c", "oracle": "#9467bd"}
ARMS = ("I", "II", "random", "farthest", "oracle")  #: every model a mission may train, in report order


def _plt():
    """pyplot on the file-only backend (the report is written without a display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    _plt().close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()


def _img(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(Path(path).read_bytes()).decode()


def summary_numbers(m) -> dict:
    """Quantiles per model and pose set, from ``eval/metrics.json``."""
    ev = json.loads((m.out / "eval" / "metrics.json").read_text())
    out = {}
    for key, rows in ev["views"].items():
        set_name, model = key.split("/")
        p = [r["psnr"] for r in rows]
        s = [r["ssim"] for r in rows]
        q = quantiles(p)
        out[key] = {**{f"psnr_{k}": round(v, 3) for k, v in q.items()},
                    **{f"ssim_{k}": round(v, 4) for k, v in quantiles(s).items()},
                    "psnr_mean": round(float(np.mean(p)), 3), "ssim_mean": round(float(np.mean(s)), 4), "n": len(p)}
    return out


def by_altitude(heights, psnr_by_model: dict, bands: int = 3) -> list[dict]:
    """Held-out PSNR per altitude band: where a flight helped and where it did not (a 10%
    quantile says how bad the worst views are, not where they are). ``heights`` (N,) are the
    poses' altitudes, ``psnr_by_model`` maps a model name to its N per-pose PSNRs; the
    altitude range is cut into ``bands`` equal bands (the top one closed). One row per
    non-empty band: its bounds, pose count and each model's mean PSNR."""
    z = np.asarray(heights, float).reshape(-1)
    if bands < 1:
        raise ValueError(f"bands must be at least 1, got {bands}")
    for name, v in psnr_by_model.items():
        if np.shape(v) != z.shape:
            raise ValueError(f"{name}: {np.size(v)} PSNRs for {z.size} poses")
    if z.size == 0:
        return []
    edges = np.linspace(z.min(), z.max(), bands + 1)
    band = np.clip(np.searchsorted(edges, z, side="right") - 1, 0, bands - 1)
    rows = []
    for b in range(bands):
        m = band == b
        if m.any():
            rows.append({"lo_m": round(float(edges[b]), 2), "hi_m": round(float(edges[b + 1]), 2), "n": int(m.sum()),
                         **{name: round(float(np.mean(np.asarray(v, float)[m])), 3) for name, v in psnr_by_model.items()}})
    return rows


def _cdf_figure(ev: dict, set_name: str) -> str:
    plt = _plt()

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for key, rows in ev["views"].items():
        s, model = key.split("/")
        if s != set_name:
            continue
        for ax, metric in zip(axes, ("psnr", "ssim")):
            v = np.sort([r[metric] for r in rows])
            ax.step(v, np.arange(1, len(v) + 1) / len(v), where="post", label=f"flight {model}" if model in ("I", "II")
                    else f"{model} extra", color=COLOURS.get(model))
    for ax, metric in zip(axes, ("PSNR (dB)", "SSIM")):
        ax.set_xlabel(metric)
        ax.set_ylabel("fraction of views")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    fig.suptitle(f"CDF over {set_name} poses")
    return _png(fig)


def _map_figure(m) -> str:
    plt = _plt()

    cands, probs = m.quality()
    f = json.loads((m.out / "filter.json").read_text())
    low, outlier = np.array(f["low"], bool), np.array(f["outlier"], bool)
    plan = json.loads((m.out / "plan.json").read_text())
    survey = m._captured_positions([m.cfg.survey_flight])
    occ = m.occupancy()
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
    path = np.array([plan["start"]] + [p["position_m"] for p in plan["poses"]])
    ax.plot(path[:, 0], path[:, 1], "-", c="#d62728", lw=1.8, label="flight II (plan)")
    ax.scatter(path[1:, 0], path[1:, 1], c="#d62728", s=18, zorder=5)
    ax.scatter([path[0, 0]], [path[0, 1]], marker="*", c="k", s=120, label="start", zorder=6)
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3)
    ax.set_title("quality map, low-quality regions and flown paths (top-down)")
    return _png(fig)


def _cloud_figure(m) -> str:
    plt = _plt()
    from plyfile import PlyData

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.6))
    for ax, name in zip(axes, ("I", "II")):
        path = m.out / f"pointcloud_{name}.ply"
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
    return _png(fig)


def worst_far_error(rows: list[dict], fraction: float = 0.1) -> dict | None:
    """Where the worst views go wrong: over the ``fraction`` of ``rows`` (per-view metrics with
    ``psnr``, ``far_error`` and ``far_pixels``, as :meth:`Mission._eval_model` writes them) with
    the lowest PSNR, the share of their summed squared error that lies on far background or
    sky (each view's mean squared error is ``10^(-psnr/10)``), and the share of their pixels
    that show it. None when the rows carry no ``far_error`` (a folder from before it)."""
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must lie in (0, 1], got {fraction}")
    if not rows or any("far_error" not in r for r in rows):
        return None
    psnr = np.array([r["psnr"] for r in rows], float)
    k = max(1, int(round(fraction * len(rows))))
    worst = np.argsort(psnr, kind="stable")[:k]
    mse = 10.0 ** (-np.minimum(psnr[worst], 1e3) / 10.0)
    far = np.array([rows[i]["far_error"] for i in worst], float)
    pixels = np.array([rows[i]["far_pixels"] for i in worst], float)
    return {"n": int(k), "far_error": round(float((mse * far).sum() / mse.sum()), 4),
            "far_pixels": round(float(pixels.mean()), 4)}


def headline(numbers: dict) -> dict:
    """The comparisons the mission is judged by, on the held-out 10% PSNR quantile: flight II's
    rise over flight I (``psnr_q10_rise``) and its lead over each baseline trained with the same
    number of extra images (``psnr_q10_lead_<arm>``), in dB; only those whose figures exist."""
    out = {}
    ii = numbers.get("psnr_q10_II")
    if ii is None:
        return out
    if numbers.get("psnr_q10_I") is not None:
        out["psnr_q10_rise"] = round(ii - numbers["psnr_q10_I"], 3)
    for arm in ARMS:
        if arm not in ("I", "II") and numbers.get(f"psnr_q10_{arm}") is not None:
            out[f"psnr_q10_lead_{arm}"] = round(ii - numbers[f"psnr_q10_{arm}"], 3)
    return out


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


def write_report(m) -> dict:
    out = m.out
    rec = m.records
    c = m.cfg
    numbers = {"scene": m.truth.scene.name if m.truth is not None else None, "seed": c.seed,
               "n_survey_images": rec["flight_I"]["frames"], "n_extra_images": rec["flight_II"]["frames"],
               "stages": {k: v for k, v in rec.items()}}
    body = [f"<h1>FlyNeRF mission report</h1><p>{html.escape(str(out.resolve()))}</p>"]
    warnings = flight_warnings(rec)
    if warnings:
        numbers["warnings"] = warnings
        body.append("<div style='border:2px solid #c00;padding:6px'><b>Warnings</b><ul>"
                    + "".join(f"<li>{html.escape(w)}</li>" for w in warnings) + "</ul></div>")
    has_eval = (out / "eval" / "metrics.json").is_file()
    if has_eval:
        ev = json.loads((out / "eval" / "metrics.json").read_text())
        q = summary_numbers(m)
        numbers["metrics"] = q
        for model in ARMS:
            key = f"heldout/{model}"
            if key in q:
                for qq in ("q25", "q10", "q05"):
                    numbers[f"psnr_{qq}_{model}"] = q[key][f"psnr_{qq}"]
        if "oracle_map" in rec:
            numbers["oracle_map_spearman_psnr"] = rec["oracle_map"]["map_spearman_psnr"]
        for model in ("I", "II"):
            if f"candidates/{model}" in q:
                numbers[f"psnr_q10_{model}_candidates"] = q[f"candidates/{model}"]["psnr_q10"]
        numbers.update(headline(numbers))
        rows = []
        for key, v in q.items():
            rows.append(f"<tr><td>{key}</td><td>{v['n']}</td><td>{v['psnr_q25']:.2f}</td><td>{v['psnr_q10']:.2f}</td>"
                        f"<td>{v['psnr_q05']:.2f}</td><td>{v['psnr_mean']:.2f}</td><td>{v['ssim_q10']:.3f}</td>"
                        f"<td>{v['ssim_mean']:.3f}</td></tr>")
        body.append("<h2>Table II: PSNR quantiles (dB)</h2><p>held-out poses (no flight captured there); candidate "
                    "poses beside them. I = survey only; II = survey + the evaluator-driven plan; random / farthest = "
                    "survey + the same number of extra images at random candidates / by farthest-point coverage, "
                    "trained identically to II; oracle (when run) = survey + the extra images the same filter and "
                    "selection pick from the true quality map (simulation's ground truth), trained the same way.</p>"
                    "<table border=1 cellpadding=4><tr><th>poses/model</th><th>n</th>"
                    "<th>q0.25</th><th>q0.10</th><th>q0.05</th><th>mean</th><th>SSIM q0.10</th><th>SSIM mean</th></tr>"
                    + "".join(rows) + "</table>")
        if "psnr_q10_rise" in numbers:
            leads = [f"{numbers[k]:+.2f} dB over {k.rsplit('_', 1)[1]}" for k in
                     ("psnr_q10_lead_random", "psnr_q10_lead_farthest", "psnr_q10_lead_oracle") if k in numbers]
            body.append(f"<p><b>Held-out 10% PSNR: flight II {numbers['psnr_q10_rise']:+.2f} dB over flight I"
                        + ("; " + ", ".join(leads) if leads else "") + ".</b></p>")
        if "oracle_map" in rec:
            body.append(f"<p>The quality map against the truth: Spearman rank correlation "
                        f"{rec['oracle_map']['map_spearman_psnr']:.3f} with the true PSNR of the "
                        f"{rec['oracle_map']['candidates']} candidates' flight-I renders.</p>")
        from flynerf.shared.survey import load_poses

        heights = [p.position_m[2] for p in load_poses(out / "eval" / "heldout_poses.json")]
        models = [k for k in ARMS if f"heldout/{k}" in ev["views"]]
        alt = by_altitude(heights, {k: [r["psnr"] for r in ev["views"][f"heldout/{k}"]] for k in models})
        numbers["heldout_psnr_by_altitude"] = alt
        body.append("<h2>Held-out PSNR by altitude (mean, dB)</h2><table border=1 cellpadding=4><tr><th>altitude</th>"
                    "<th>n</th>" + "".join(f"<th>{k}</th>" for k in models) + "</tr>"
                    + "".join(f"<tr><td>{r['lo_m']:.1f}-{r['hi_m']:.1f} m</td><td>{r['n']}</td>"
                              + "".join(f"<td>{r[k]:.2f}</td>" for k in models) + "</tr>" for r in alt) + "</table>")
        far = {k: worst_far_error(ev["views"][f"heldout/{k}"]) for k in models}
        far = {k: v for k, v in far.items() if v is not None}
        if far:
            numbers["heldout_worst10_far_error"] = far
            numbers.update({f"far_error_worst10_{k}": v["far_error"] for k, v in far.items()})
            n = next(iter(far.values()))["n"]
            body.append(f"<h2>Where the worst views go wrong</h2><p>the {n} held-out views with the lowest PSNR (the "
                        f"10% the quantile speaks of): the share of their squared error on sky or background at least "
                        f"{c.far_m:g} m away (true depth), which no capture inside the flight volume can do much "
                        "about, and the share of their pixels that show it.</p><table border=1 cellpadding=4><tr><th></th>"
                        + "".join(f"<th>{k}</th>" for k in far) + "</tr><tr><td>error</td>"
                        + "".join(f"<td>{v['far_error']:.0%}</td>" for v in far.values()) + "</tr><tr><td>pixels</td>"
                        + "".join(f"<td>{v['far_pixels']:.0%}</td>" for v in far.values()) + "</tr></table>")
        body.append(f"<h2>CDFs (the paper's Fig. 5)</h2><img src='{_cdf_figure(ev, 'heldout')}'>"
                    f"<img src='{_cdf_figure(ev, 'candidates')}'>")
        # before/after (Table I): GT, I, II, with predicted quality
        renders = out / "eval" / "renders"
        cells = []
        for k in range(6):
            names = ["gt", "I", "II"]
            paths = [renders / f"heldout_{k}_{n}.png" for n in names]
            if not all(p.is_file() for p in paths):
                break
            from PIL import Image

            imgs = np.stack([np.asarray(Image.open(p).convert("RGB")) for p in paths[1:]])
            pred = m.scorer.score(imgs) if m.scorer is not None else [np.nan, np.nan]
            rI, rII = ev["views"]["heldout/I"][k], ev["views"]["heldout/II"][k]
            cells.append(f"<tr><td><img src='{_img(paths[0])}' width=200></td>"
                         f"<td><img src='{_img(paths[1])}' width=200><br>evaluator {pred[0]:.2f}, {rI['psnr']:.1f} dB, "
                         f"SSIM {rI['ssim']:.2f}</td><td><img src='{_img(paths[2])}' width=200><br>evaluator {pred[1]:.2f}, "
                         f"{rII['psnr']:.1f} dB, SSIM {rII['ssim']:.2f}</td></tr>")
        body.append("<h2>Before / after (the paper's Table I)</h2><table border=1><tr><th>ground truth</th>"
                    "<th>flight I</th><th>flight II</th></tr>" + "".join(cells) + "</table>")
    rows = []
    for name in ARMS:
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
                    f"range){'' if c.input_filter else ' — the filter was off for this mission'}.</p><table border=1 "
                    "cellpadding=4><tr><th>model</th><th>images trained on</th><th>training steps</th><th>rejected</th>"
                    "<th>why</th></tr>"
                    + "".join(rows) + "</table>")
    w = c.coverage_weight
    what = ("the evaluator's probability" if w == 0 else
            f"{1 - w:g} x the evaluator's probability + {w:g} x the view coverage (the fraction of the candidate's "
            "render that at least two of flight I's views saw)")
    body.append(f"<h2>Quality map and paths</h2><p>a candidate's quality: {what}; below {c.threshold:g} it is low."
                f"</p><img src='{_map_figure(m)}'>")
    body.append(f"<h2>Point clouds</h2><img src='{_cloud_figure(m)}'>")
    body.append("<h2>Stages</h2><pre>" + html.escape(json.dumps(rec, indent=1)) + "</pre>")
    page = ("<!doctype html><html><head><meta charset='utf-8'><title>FlyNeRF mission report</title>"
            "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}td{vertical-align:top;font-size:12px}"
            "</style></head><body>" + "".join(body) + "</body></html>")
    (out / "report.html").write_text(page)
    (out / "report.json").write_text(json.dumps(numbers, indent=1))
    keys = [k for k in numbers if k.startswith(("psnr_", "inputs_", "oracle_", "far_error_"))]
    keys += ["n_survey_images", "n_extra_images", "scene", "seed"] + (["warnings"] if warnings else [])
    return {"report": str(out / "report.html"), **{k: numbers[k] for k in keys}}
