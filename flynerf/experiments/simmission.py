"""A mission in simulation, judged against the simulator's ground truth.

:class:`SimEvaluation` is a :class:`~flynerf.ground.mission.MissionExtension`: while the drone
flies the plan it draws the held-out poses, renders their truth, evaluates flight I and trains
and evaluates the comparison arms (random, farthest point, and the oracle when asked for), the
first always and the others while the drone is still in the air; after flight II it evaluates
flight II and trains and evaluates the arms left; the report gets the
paper's Table II and Fig. 5, the headline comparisons, by altitude and where the worst views
go wrong. None of this runs on a real drone's mission.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
from PIL import Image

from flynerf.ground.mission import Mission
from flynerf.ground.mission.report import ReportSection, img
from flynerf.shared.geometry import cam2world_from_yaw_pitch
from flynerf.shared.survey import load_poses
from flynerf.sim.groundtruth import SimTruth

from .arms import oracle_map, train_baseline
from .figures import ARMS, by_altitude, cdf_figure, headline, summary_numbers, worst_far_error
from .heldout import eval_model, gather_metrics, heldout_poses

__all__ = ["ExperimentConfig", "EXPERIMENT_PRESETS", "SimEvaluation", "scene_place"]


@dataclass(frozen=True)
class ExperimentConfig:
    """How a simulated mission is judged (none of it changes what the mission does)."""

    eval_poses: int = 160
    """held-out poses; the figures are quantiles of their PSNR (with 40 the 10% quantile rests on 4 views)"""
    eval_min_distance_m: float = 2.0  #: held-out poses keep this far from every captured pose
    far_m: float = 40.0
    """a held-out pixel whose true depth is at least this (or the sky) is far background, which no
    capture inside the flight volume can do much about (docs/experiments/far-background.md)"""
    candidate_eval_max: int = 60  #: candidate poses also scored against ground truth
    baselines: bool = True  #: train the random and farthest-point arms
    oracle_baseline: bool = False
    """one more arm: the same filter and selection fed the true quality map (docs/experiments/oracle.md)"""
    oracle_at_db: float | None = None
    """the oracle's threshold in true PSNR; None: where as many candidates are low as in the evaluator's map"""

    def __post_init__(self):
        for name in ("eval_poses", "candidate_eval_max"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a whole number >= 1, got {v!r}")
        if not self.far_m > 0:
            raise ValueError(f"far_m must be a positive distance in metres, got {self.far_m!r}")
        if self.oracle_at_db is not None and not math.isfinite(self.oracle_at_db):
            raise ValueError(f"oracle_at_db must be a finite PSNR in dB, or None to match the map's low share, "
                             f"got {self.oracle_at_db}")


EXPERIMENT_PRESETS = {"quick": dict(eval_poses=60, candidate_eval_max=30), "default": {},
                      "full": dict(eval_poses=240, candidate_eval_max=120)}


def scene_place(truth: SimTruth) -> dict:
    """MissionConfig fields for where a mission in a simulated scene flies: its flight volume,
    its bounds as the region of interest, its look-at point."""
    lo, hi = truth.scene.flight_volume_array()
    blo, bhi = truth.scene.bounds_array()
    return dict(geofence_lo=tuple(lo), geofence_hi=tuple(hi), roi_lo=tuple(blo), roi_hi=tuple(bhi),
                look_at=tuple(truth.scene.look_at))


class SimEvaluation:
    def __init__(self, truth: SimTruth, cfg: ExperimentConfig = ExperimentConfig()):
        self.truth = truth
        self.cfg = cfg

    def arms(self) -> tuple[str, ...]:
        c = self.cfg
        return (("random", "farthest") + (("oracle",) if c.oracle_baseline else ())) if c.baselines else ()

    def while_flying(self, m: Mission) -> None:
        # the arms' sizes are the plan's, known already
        if "oracle" in self.arms():
            m.stage("oracle_map", lambda: oracle_map(m, self.truth, self.cfg.oracle_at_db))
        m.stage("heldout_poses", lambda: heldout_poses(m, self.truth, self.cfg, self.arms()))
        m.stage("eval_I", lambda: eval_model(m, "I", self.cfg.far_m))
        for i, kind in enumerate(self.arms()):  # the first always: its steps are the other arms' budget
            if i and m.drone.flight_over(m.cfg.plan_id):
                break  # the drone is down: flight II's NeRF first, the other arms after it
            self._arm(m, kind)

    def after_training(self, m: Mission) -> None:
        m.stage("eval_II", lambda: eval_model(m, "II", self.cfg.far_m))
        for kind in self.arms():
            if f"baseline_{kind}" not in m.records:
                self._arm(m, kind)
        m.stage("evaluate", lambda: gather_metrics(m))

    def _arm(self, m: Mission, kind: str) -> None:
        """A comparison arm's NeRF (stage ``baseline_<kind>``), then its evaluation."""
        train_baseline(m, self.truth, kind)
        m.stage(f"eval_{kind}", lambda: eval_model(m, kind, self.cfg.far_m))

    def report(self, m: Mission) -> ReportSection:
        out, rec = m.out, m.records
        numbers = {"scene": self.truth.scene.name}
        body = []
        ev = json.loads((out / "eval" / "metrics.json").read_text())
        q = summary_numbers(ev)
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
                        f"{self.cfg.far_m:g} m away (true depth), which no capture inside the flight volume can do much "
                        "about, and the share of their pixels that show it.</p><table border=1 cellpadding=4><tr><th></th>"
                        + "".join(f"<th>{k}</th>" for k in far) + "</tr><tr><td>error</td>"
                        + "".join(f"<td>{v['far_error']:.0%}</td>" for v in far.values()) + "</tr><tr><td>pixels</td>"
                        + "".join(f"<td>{v['far_pixels']:.0%}</td>" for v in far.values()) + "</tr></table>")
        body.append(f"<h2>CDFs (the paper's Fig. 5)</h2><img src='{cdf_figure(ev, 'heldout')}'>"
                    f"<img src='{cdf_figure(ev, 'candidates')}'>")
        # before/after (Table I): GT, I, II, with predicted quality
        renders = out / "eval" / "renders"
        cells = []
        preds = self._table_scores(m, 6)
        for k in range(6):
            names = ["gt", "I", "II"]
            paths = [renders / f"heldout_{k}_{n}.png" for n in names]
            if not all(p.is_file() for p in paths):
                break

            pred = preds(k, paths[1:])
            rI, rII = ev["views"]["heldout/I"][k], ev["views"]["heldout/II"][k]
            cells.append(f"<tr><td><img src='{img(paths[0])}' width=200></td>"
                         f"<td><img src='{img(paths[1])}' width=200><br>evaluator {pred[0]:.2f}, {rI['psnr']:.1f} dB, "
                         f"SSIM {rI['ssim']:.2f}</td><td><img src='{img(paths[2])}' width=200><br>evaluator {pred[1]:.2f}, "
                         f"{rII['psnr']:.1f} dB, SSIM {rII['ssim']:.2f}</td></tr>")
        body.append("<h2>Before / after (the paper's Table I)</h2><table border=1><tr><th>ground truth</th>"
                    "<th>flight I</th><th>flight II</th></tr>" + "".join(cells) + "</table>")
        return ReportSection(numbers, tuple(body))

    @staticmethod
    def _table_scores(m, n: int):
        """A function (k, [render paths of I and II]) -> the evaluator's two scores of held-out
        view k: from the saved renders, or, for an evaluator that takes evidence, from each
        arm's NeRF rendered there again beside its own training images."""
        if m.scorer is None:
            return lambda k, paths: [np.nan, np.nan]
        if not m.scorer.needs_evidence:
            return lambda k, paths: m.scorer.score(np.stack([np.asarray(Image.open(p).convert("RGB")) for p in paths]))
        from flynerf.ground.evaluator.runscore import dataset_references, score_views

        poses = load_poses(m.out / "eval" / "heldout_poses.json")[:n]
        cams = [(cam2world_from_yaw_pitch(q.position_m, q.yaw_deg, q.pitch_deg), m.intrinsics()) for q in poses]
        scores = []
        for arm in ("I", "II"):
            model = m.model(arm)
            scores.append(score_views(model, m.scorer, cams, dataset_references(model, m.out / "train" / arm))[0])
        return lambda k, paths: [scores[0][k], scores[1][k]]
