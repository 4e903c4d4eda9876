"""The mission, as resumable stages on disk.

flight I (the survey) -> ingest -> train -> candidates -> quality map -> filter -> plan ->
send (signed; the drone validates and answers) -> flight II -> ingest -> train on all images
-> exports -> report. In one flight, flight I's NeRF trains while the survey streams, the plan
is made from it as it stands at the survey's end and the rest of its training runs while the
drone, still in the air, flies the plan; flight II's NeRF then grows from the plan's captures as
they arrive, unless a comparison arm (trained on all its captures at once) is judged against it.

Each stage writes its artifacts under the mission folder and its record last
(:class:`~.stages.StageRunner`); a rerun skips every stage whose record exists. The drone is
only reached through Zenoh: frames and statuses through :class:`Ingest`, the plan through the
plan key. Extensions (:class:`MissionExtension`, the experiments layer in simulation) add
stages while the drone flies the plan and after flight II, and a section to the report.
"""

from __future__ import annotations

import math
import shutil
import threading
import time
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from flynerf.ground.nerf.data import load_dataset
from flynerf.ground.nerf.device import resolve_device
from flynerf.ground.nerf.export import mesh, point_cloud, write_mesh, write_point_cloud
from flynerf.ground.nerf.runfolder import load_run, save_run, warm_start
from flynerf.ground.nerf.trainer import Trainer
from flynerf.ground.planner import (CandidateConfig, Candidates, LowRegions, OccupancyMap, Plan, PlanError,
                                    QualityMap, candidate_grid, low_regions, nerf_density_fn, plan,
                                    score_candidates, write_qgc_plan)
from flynerf.ground.evaluator.evidence import ReferenceViews
from flynerf.ground.planner.coverage import CoverageConfig, ViewCoverage
from flynerf.ground.plansend import PlanCounter, make_plan, send_plan
from flynerf.ground.plansend import PlanError as SendError
from flynerf.shared.states import DroneState

from . import datasets
from .config import MissionConfig, keep_out_boxes
from .nerf import evaluator_notes, recipe, train_config, train_run
from .report import ReportSection, write_report
from .drone import DroneLink
from .growing import grow_with_flight
from .stages import MissionError, MissionStopped, StageRunner
from .view import show_stage

__all__ = ["Mission", "MissionError", "MissionStopped", "MissionExtension"]

class MissionExtension(Protocol):
    """Stages a mission runs beside its own (the held-out evaluation and baselines in simulation)."""

    def while_flying(self, m: "Mission") -> None:
        """After the plan is accepted, while the drone flies it."""

    def after_training(self, m: "Mission") -> None:
        """After flight II's model is trained, before the exports."""

    def report(self, m: "Mission") -> ReportSection | None:
        """Numbers and HTML for the report."""


class Mission:
    def __init__(self, out: Path, cfg: MissionConfig, ingest=None, session=None, scorer=None,
                 plan_key: bytes | None = None, say: Callable[[str], None] = print,
                 stop: threading.Event | None = None, compute_lock=None, view=None,
                 extensions: tuple[MissionExtension, ...] = ()):
        """``ingest``/``session``: the ground's Zenoh side (not needed when every drone stage
        is already done); ``scorer``: an evaluator :class:`Scorer`. ``stop``: set it to end
        the mission at the next stage boundary (or inside a wait or a training run, which
        checkpoints); ``compute_lock``: held around every stage that is not waiting on the
        drone; ``view``: a :class:`~flynerf.ground.liveview.LiveView` shown each stage's outputs."""
        self.out = Path(out)
        self.cfg = cfg.for_evaluator("evidence" if scorer is not None and scorer.needs_evidence else "paper")
        self.ingest = ingest
        self.session = session
        self.scorer = scorer
        self.plan_key = plan_key
        self.say = say
        self.view = view
        self.extensions = tuple(extensions)
        self.stage = StageRunner(self.out, say, stop, compute_lock,
                                 on_done=lambda name: show_stage(view, self.out, name, cfg.threshold))
        self.drone = DroneLink(ingest, cfg.drone_id, self.stage.stop, say)
        self.arms: list[str] = []  #: stages that train from flight I's model, in the order they ran
        self._intrinsics = None

    @property
    def stop(self) -> threading.Event:
        return self.stage.stop

    @property
    def records(self) -> dict[str, dict]:
        return self.stage.records

    @property
    def current(self) -> str | None:
        return self.stage.current

    # -- the pipeline

    def run(self) -> dict:
        c = self.cfg
        resolve_device(c.nerf.device)  # a station told to train on a GPU it lacks says so before the flight
        if c.flights == 1 and c.train_during_survey and self.roi() is not None:
            self.stage("flight_I", self._survey_and_train, drone=True)
        else:
            self.stage("flight_I", lambda: self.drone.wait_flight(c.survey_flight, c.flight_timeout_s), drone=True)
        def train_I():
            self.stage("train_I", lambda: self._train("I", self.training_set("I", [c.survey_flight]), self._train_s_I(),
                                                      c.steps_I), checkpoints=True)

        early = self.plan_model() != "I"
        if not early:
            train_I()
        self.stage("candidates", self._candidates)
        self.stage("quality", self._quality)
        self.stage("filter", self._filter)
        self.stage("plan", self._plan)
        self.stage("send", self._send, drone=True)
        if early:  # the rest of flight I's budget while the drone flies the plan
            train_I()
        for ext in self.extensions:
            ext.while_flying(self)
        if c.flights == 1 and c.grow_during_captures and self.roi() is not None and not self.arms:
            self.stage("flight_II", self._captures_and_train, drone=True)
        else:
            self.stage("flight_II", lambda: self.drone.wait_flight(c.plan_id, c.flight_timeout_s), drone=True)
        self.train_arm("train_II", "II", lambda: (self.training_set("II", [c.survey_flight, c.plan_id]), {}))
        for ext in self.extensions:
            ext.after_training(self)
        self.stage("exports", self._exports)
        sections = [s for s in (ext.report(self) for ext in self.extensions) if s is not None]
        return self.stage("report", lambda: write_report(self.out, c, self.records, sections))

    # -- what stages share (the extensions use these too)

    def roi(self) -> list[list[float]] | None:
        c = self.cfg
        if c.roi_lo is None or c.roi_hi is None:
            return None
        return [list(map(float, c.roi_lo)), list(map(float, c.roi_hi))]

    def open_sky(self) -> bool:
        """Whether the NeRFs draw the sky from the environment map (needs a region of interest)."""
        return bool(self.cfg.nerf.model.sampler.open_sky and self.roi() is not None)

    def training_set(self, name: str, flights: list[str], extra: Path | None = None) -> Path:
        """``train/<name>/`` over ingested flights (and an extra folder of frames)."""
        sources = [datasets.flight_folder(self.out, self.cfg.drone_id, f) for f in flights] + ([extra] if extra else [])
        root, self.rejected_inputs = datasets.training_set(self.out, name, sources, self.roi(), self.cfg.input_filter)
        return root

    def captured_positions(self, flights: list[str]) -> np.ndarray:
        return datasets.captured_positions(self.out, self.cfg.drone_id, flights)

    def _train(self, name: str, data: Path, seconds: float | None = None, steps: int | None = None,
               warm_from: Path | None = None) -> dict:
        run = self.out / "runs" / name
        info, images = train_run(run, data, train_config(self.cfg, self.open_sky()), seconds, steps, warm_from,
                                 self.stop.is_set, self.say)
        return {"run": str(run.relative_to(self.out)), "images": images,
                "inputs_rejected": dict(getattr(self, "rejected_inputs", {})), **info}

    def train_arm(self, stage: str, name: str, prepare: Callable[[], tuple[Path, dict]]) -> dict:
        """Stage ``stage``: run ``name`` trained from flight I's model on the dataset that
        ``prepare()`` makes (it returns the folder and what to add to the record). The first
        arm to train (while the drone flies, in simulation; else flight II) trains ``steps_II``
        steps, or until ``train_s_II`` seconds; every later one as many steps as it did, with no
        time limit, so that the arms are compared at the same optimisation effort."""
        def fn():
            budget = {"steps": self.cfg.steps_II, "seconds": self.cfg.train_s_II}
            for arm in self.arms:
                if self.records.get(arm, {}).get("steps"):
                    budget = {"steps": int(self.records[arm]["steps"])}
                    break
            data, extra = prepare()
            return {**self._train(name, data, warm_from=self.out / "runs" / "I", **budget), **extra}

        self.arms.append(stage)
        return self.stage(stage, fn, checkpoints=True)

    def model(self, name: str):
        return load_run(self.out / "runs" / name, self.cfg.nerf.device)[0]

    def intrinsics(self):
        """The camera of flight I (every render of the mission uses it)."""
        if self._intrinsics is None:
            self._intrinsics = load_dataset(self.out / "train" / "I", holdout_every=0).intrinsics[0]
        return self._intrinsics

    def look_at(self) -> np.ndarray:
        c = self.cfg
        if c.look_at is not None:
            return np.asarray(c.look_at, float)
        if self.roi():
            lo, hi = np.asarray(self.roi())
            return np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2] + 0.25 * (hi[2] - lo[2])])
        return np.asarray(self.model("I").norm.center, float)

    def quality(self) -> QualityMap:
        return QualityMap.load(self.out / "quality")

    def plan_model(self) -> str:
        """The run the candidates, quality map and plan come from: ``I_plan`` (flight I's NeRF as
        it stood at the survey's end, ``plan_at_survey_end``) or ``I``."""
        return (self.records.get("flight_I") or {}).get("plan_model", "I")

    # -- the stages

    def _train_s_I(self) -> float:
        """Flight I's time limit: ``train_s_I`` after the survey, on top of what the run spent
        while it flew when train_I goes on from that run (its steps paced by the frames, not by
        the machine)."""
        during = (self.records.get("flight_I") or {}).get("trained_during_survey") or {}
        return self.cfg.train_s_I + (float(during.get("train_s") or 0.0) if during.get("resumed", True) else 0.0)

    def _survey_and_train(self) -> dict:
        """Flight I with its NeRF trained as the frames arrive (``train_during_survey``): the
        trainer starts once ``survey_start_share`` of the planned captures is in, and each
        ``grow_every_frames`` new frames grow it; it spends ``survey_share`` of
        its budget paced by the frames in over the survey's planned captures, its grid's
        learning rates ramped up by them (``survey_lr_ramp``) and its finest level held back
        (``survey_hold_finest``). When the survey
        has ended and every frame is in, the run is saved as ``runs/I_plan``, which the plan is
        made from (``plan_at_survey_end``); once the plan is sent, train_I goes on from the grown
        run, saved as ``runs/I`` too, its learning-rate decay started again (``resume_survey_run``,
        ``survey_lr_restart``), or trains flight I's NeRF anew on every frame."""
        c = self.cfg
        self.drone.need("waiting for the survey")
        run = self.out / "runs" / "I"
        if run.exists():  # a stop mid-survey: the growth starts over (train_I resumes only a whole-survey run)
            shutil.rmtree(run)
        tc = train_config(c, self.open_sky())

        def start(ds):
            tr = Trainer(ds, tc, log=lambda m: None)
            if c.survey_hold_finest:
                tr.max_level = max(len(tc.model.field.res_schedule) - 2, 0)
            return tr

        def planned():  # the survey's planned captures, once the drone has said
            st = self.drone.status()
            return st.planned if st is not None and st.flight_id == c.survey_flight else 0

        def ramp(tr, planned):
            tr.lr_scale = (min(1.0, len(tr.ds.train_idx) / planned) if planned else 1.0) ** c.survey_lr_ramp

        g = grow_with_flight(self, c.survey_flight, "I", [c.survey_flight], start, share=c.survey_share,
                             steps=c.steps_I, seconds=c.train_s_I, planned=planned,
                             start_at=lambda p: max(2, math.ceil(c.survey_start_share * p)) if p else math.inf,
                             min_frames=2, before_chunk=ramp, after="after the survey")
        tr = g.trainer
        early = {}
        if tr is not None:
            snap = self.out / "runs" / "I_plan"
            shutil.rmtree(snap, ignore_errors=True)
            if c.resume_survey_run:
                if c.survey_lr_restart:
                    tr.decay_from = tr.step
                save_run(run, tr)
                if c.plan_at_survey_end:
                    shutil.copytree(run, snap)
            else:
                save_run(snap, tr)
            if c.plan_at_survey_end:
                early = {"plan_model": "I_plan"}
        rec = self.drone.wait_flight(c.survey_flight, 30)
        return {**rec, **early,
                "trained_during_survey": {**g.record(), "resumed": bool(tr is not None and c.resume_survey_run)}}

    def _captures_and_train(self) -> dict:
        """Flight II with its NeRF grown from flight I's as the plan's captures arrive
        (``grow_during_captures``): it starts on the first capture in and takes the new ones each
        ``grow_every_frames``; ``captures_share`` of flight II's steps are paced by the captures in
        over the plan's, the rest train once the drone is down (train_II goes on from the grown
        run, ``runs/II``, its decay started again as flight I's is). Used only when no comparison
        arm trained before it: the arms train on all their captures at once, and flight II is
        compared with them only when it trains as they do."""
        c = self.cfg
        self.drone.need(f"waiting for flight {c.plan_id}")
        run = self.out / "runs" / "II"
        if run.exists():  # a stop mid-flight: the growth starts over
            shutil.rmtree(run)

        def planned():  # the drone's count of the plan's captures, else the plan's
            st = self.drone.status()
            if st is not None and st.flight_id == c.plan_id and st.planned:
                return st.planned
            return int((self.records.get("plan") or {}).get("captures") or 0)

        g = grow_with_flight(self, c.plan_id, "II", [c.survey_flight, c.plan_id],
                             lambda ds: warm_start(self.out / "runs" / "I", ds, log=lambda m: None, device=c.nerf.device),
                             share=c.captures_share, steps=c.steps_II, seconds=c.train_s_II, planned=planned,
                             after="once the drone is down")
        if g.trainer is not None:
            if c.survey_lr_restart:
                g.trainer.decay_from = g.trainer.step
            save_run(run, g.trainer)
        return {**self.drone.wait_flight(c.plan_id, 30), "trained_during_flight": g.record()}

    def _candidates(self) -> dict:
        c = self.cfg
        region = None
        if self.roi():
            lo, hi = np.asarray(self.roi())
            region = (lo - c.occupancy_margin_m, hi + c.occupancy_margin_m)
        occ = OccupancyMap.from_density(nerf_density_fn(self.model(self.plan_model()), c.occupancy_cell_m), c.geofence_lo,
                                        c.geofence_hi, c.occupancy_cell_m, c.occupancy_alpha,
                                        region=region).with_boxes(keep_out_boxes(c.keep_out))
        occ.save(self.out)
        cc = CandidateConfig(lo=c.geofence_lo, hi=c.geofence_hi, increment_m=c.candidate_increment_m,
                             look_at=tuple(self.look_at()), min_alt_m=c.min_alt_m, clearance_m=c.clearance_m)
        cands = candidate_grid(cc, occ)
        cands.save(self.out)
        return {"candidates": len(cands), "lattice": list(cands.shape), "rejected": cands.rejected,
                "occupied_cells": int(occ.occupied.sum())}

    def _quality(self) -> dict:
        if self.scorer is None:
            raise MissionError("the quality map needs an evaluator model (Scorer)")
        t = time.perf_counter()
        w = self.cfg.coverage_weight
        model = self.model(self.plan_model())
        coverage = refs = None
        if w > 0 or self.scorer.needs_evidence:
            ds = load_dataset(self.out / "train" / "I", holdout_every=0)
            coverage = ViewCoverage.from_model(model, ds.cam2world, ds.intrinsics,
                                               CoverageConfig(max_angle_deg=self.cfg.coverage_max_angle_deg))
            if self.scorer.needs_evidence:  # the survey's own images, reprojected into each candidate
                refs = ReferenceViews.from_coverage(coverage, ds.images)
        q = score_candidates(model, self.scorer, Candidates.load(self.out), self.intrinsics(), self.out / "quality",
                             progress=lambda i, n: self.say(f"  rendered {i}/{n} candidates") if i % 50 == 0 else None,
                             coverage=coverage if w > 0 else None, coverage_weight=w, references=refs)
        notes = evaluator_notes(recipe(train_config(self.cfg, self.open_sky())), getattr(self.scorer, "recipe", None),
                                self.roi() is not None)
        for line in notes:
            self.say(f"  note: {line}")
        out = {"scored": len(q), "low": int((q.quality < self.cfg.threshold).sum()), "evaluator_notes": notes,
               "mean_probability": float(np.mean(q.probability)) if len(q) else None, "coverage_weight": w}
        if q.coverage is not None and len(q):
            out["mean_coverage"] = round(float(np.mean(q.coverage)), 4)
            out["mean_quality"] = round(float(np.mean(q.quality)), 4)
        return {**out, "render_and_score_s": round(time.perf_counter() - t, 1)}

    def _filter(self) -> dict:
        q = self.quality()
        low = low_regions(q.candidates, q.quality, self.cfg)
        low.save(self.out)
        return {**low.summary(), "max_jump": self.cfg.max_jump}

    def _plan(self) -> dict:
        c = self.cfg
        start = self.drone.start_position(c.min_alt_m)
        tele = self.drone.telemetry(5.0)  # start_position had telemetry: it is there
        battery = tele.battery_pct
        try:
            p = plan(self.quality(), LowRegions.load(self.out), OccupancyMap.load(self.out), start,
                     self.captured_positions([c.survey_flight]), c, battery_pct=battery, airborne=tele.in_air)
        except PlanError as e:
            raise MissionError(f"{e} (battery {battery:.0f}%, {c.energy.reserve_pct:g}% kept in reserve)") from None
        p.save(self.out)
        t = self.drone.telemetry(5.0, lambda t: t.origin_lla is not None)
        origin = tuple(t.origin_lla) if t is not None else None
        if origin is not None:
            write_qgc_plan(self.out / "plan.plan", list(p.poses), origin, c.speed_mps, geofence=[c.geofence_lo, c.geofence_hi])
        else:
            self.say("  no global position from the drone yet: plan.plan (QGroundControl) not written")
        s = p.summary()
        return {**{k: s[k] for k in ("captures", "waypoints", "path_m", "unreachable_candidates")},
                "origin_lla": list(origin) if origin is not None else None, "battery_pct": round(battery, 1),
                "battery_needed_pct": round(c.energy.pct(p.flight_s, p.path_m), 1), **{k: s[k] for k in list(s)[4:]}}

    def _send(self) -> dict:
        self.drone.need("sending the plan")
        c = self.cfg
        def taken(st):  # sent before this station restarted (or its answer lost): never twice
            self.say(f"  the drone took plan {c.plan_id} already (now {st.state.value}): not sent again")
            return {"accepted": True, "reason": f"the drone took it already (now {st.state.value})", "signed": None}

        st = self.drone.heard(10.0)
        if st is not None and st.flight_id == c.plan_id:
            return taken(st)
        held = st is not None and st.state == DroneState.HOLDING
        if c.flights == 1 and not held:
            self.say(f"  one flight asked for, but the drone is {st.state.value if st else 'not heard'} "
                     "(its agent holds after the survey only with --hold-for-plan): the plan is a second flight")
        try:
            seq = c.plan_seq if c.plan_seq is not None else PlanCounter(c.plan_counter).next(c.drone_id)
            plan_ = make_plan(c.drone_id, c.plan_id, seq, c.station_id, list(Plan.load(self.out).poses), c.speed_mps,
                              key=self.plan_key)
            reply = send_plan(self.session, plan_, timeout_s=20)
        except SendError as e:
            raise MissionError(str(e)) from None
        if not reply.accepted:
            if (st := self.drone.status()) is not None and st.flight_id == c.plan_id:
                return taken(st)
            raise MissionError(f"the drone refused the plan: {reply.reason}")
        return {"accepted": True, "reason": reply.reason, "signed": self.plan_key is not None, "plan_seq": seq,
                "accepted_at": round(time.time(), 3), "drone_holding": held}

    def _exports(self) -> dict:
        res = {}
        for name in ("I", "II"):
            ds = load_dataset(self.out / "train" / name, holdout_every=0)
            pts, cols = point_cloud(self.model(name), ds, max_points=60_000)
            write_point_cloud(self.out / f"pointcloud_{name}.ply", pts, cols)
            res[f"points_{name}"] = len(pts)
        try:
            v, f, col = mesh(self.model("II"))
            write_mesh(self.out / "mesh_II.ply", v, f, col)
            res["mesh_faces_II"] = len(f)
        except ValueError as e:
            res["mesh_error"] = str(e)
        return res
