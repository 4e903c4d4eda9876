"""The two-flight mission, as resumable stages on disk.

flight I (the survey) -> ingest -> train -> candidates -> quality map -> filter -> plan ->
send (signed; the drone validates and answers) -> flight II -> ingest -> train on all images
-> [simulation: held-out evaluation, random and farthest-point baselines] -> report.

Each stage writes its outputs under the mission folder and a ``stages/<name>.json`` record
last; a rerun skips every stage whose record exists (delete a record to redo it). The drone
side is only reached through Zenoh: frames and statuses through :class:`Ingest`, the plan
through the plan key.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import threading
import time
from pathlib import Path
from typing import Callable

import numpy as np

from flynerf.shared.files import atomic_write
from flynerf.shared.messages import CapturePose

from .config import MissionConfig

__all__ = ["Mission", "MissionError", "MissionStopped", "evaluator_notes"]

log = logging.getLogger(__name__)


class MissionError(RuntimeError):
    pass


class MissionStopped(MissionError):
    """The mission was asked to stop; every finished stage is on disk and a rerun goes on."""


#: stages that wait on the drone, not on this machine's CPU/GPU
DRONE_STAGES = ("flight_I", "send", "flight_II")


def _json(path: Path, body) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, json.dumps(body, indent=1), fsync=False)


def sky_cells(cfg: MissionConfig, open_sky: bool) -> int:
    """The sky profile's cells of the mission's NeRFs: ``nerf_sky_profile`` with the open sky, none without."""
    return cfg.nerf_sky_profile if open_sky else 0


def evaluator_notes(cfg: MissionConfig, open_sky: bool, has_roi: bool, sky: float | None, ground: float | None,
                    share: float | None, profile: int | None = None) -> list[str]:
    """Where the renders the evaluator learned from (its card's open-sky margin, far ground,
    box share and sky profile; None: none, mixed or not known) differ from those of a mission
    with ``cfg`` whose NeRFs have the open sky or not (``open_sky``): one line each, with the
    setting that would render what it learned."""
    out = []
    if (sky is not None) != open_sky:
        out.append(f"the evaluator learned from renders {'with' if sky is not None else 'without'} the open sky, "
                   f"this mission's NeRF has it {'on' if open_sky else 'off'}"
                   + (" (--set open_sky=true renders what it learned)" if sky is not None and has_roi else
                      " (--set open_sky=false renders what it learned)" if sky is None else ""))
    mine = cfg.far_ground_m if np.isfinite(cfg.far_ground_m) else None
    if sky is not None and open_sky and ground != mine:
        say_m = lambda m: "off" if m is None else f"at {m:g} m"  # noqa: E731
        out.append(f"the evaluator learned from renders with the far ground {say_m(ground)}, this mission's is {say_m(mine)}")
    if share is not None and abs(share - cfg.nerf_inner_share) > 1e-9:
        out.append(f"the evaluator learned from NeRFs whose box of interest took {share:g} of the grid, this mission's "
                   f"takes {cfg.nerf_inner_share:g} (--set nerf_inner_share={share:g} renders what it learned)")
    mine = sky_cells(cfg, open_sky)
    if profile is not None and sky is not None and open_sky and profile != mine:
        say_p = lambda n: f"a sky profile of {n} cells" if n else "no sky profile"  # noqa: E731
        out.append(f"the evaluator learned from NeRFs with {say_p(profile)}, this mission's have {say_p(mine)} "
                   f"(--set nerf_sky_profile={profile} renders what it learned)")
    return out


class Mission:
    def __init__(self, out: Path, cfg: MissionConfig, ingest=None, session=None, scorer=None,
                 plan_key: bytes | None = None, truth=None, say: Callable[[str], None] = print,
                 stop: threading.Event | None = None, compute_lock=None, view=None):
        """``ingest``/``session``: the ground's Zenoh side (not needed when every drone stage
        is already done); ``scorer``: an evaluator :class:`Scorer`; ``truth``: a
        :class:`SimTruth` in simulation (enables evaluation and baselines). ``stop``: set it
        to end the mission at the next stage boundary (or inside a wait or a training run,
        which checkpoints); ``compute_lock``: held around every stage that is not waiting on
        the drone, so that a station serving several drones trains one NeRF at a time;
        ``view``: a :class:`~flynerf.ground.liveview.LiveView` shown each stage's outputs."""
        self.out = Path(out)
        self.cfg = cfg
        self.ingest = ingest
        self.session = session
        self.scorer = scorer
        self.plan_key = plan_key
        self.truth = truth
        self.say = say
        self.stop = stop or threading.Event()
        self.compute_lock = compute_lock
        self.view = view
        self.current: str | None = None  #: the stage running now (None between stages)
        self.records: dict[str, dict] = {}
        (self.out / "stages").mkdir(parents=True, exist_ok=True)

    # -- stage machinery

    def stage(self, name: str, fn: Callable[[], dict]) -> dict:
        rec = self.out / "stages" / f"{name}.json"
        if rec.is_file():
            self.records[name] = json.loads(rec.read_text())
            self.say(f"[{name}] done before, skipped")
            self._show(name)
            return self.records[name]
        if self.stop.is_set():
            raise MissionStopped(f"stopped before {name}")
        self.say(f"[{name}] ...")
        self.current = name
        t = time.perf_counter()
        lock = self.compute_lock if self.compute_lock is not None and name not in DRONE_STAGES else contextlib.nullcontext()
        try:
            with lock:
                result = fn()
        finally:
            self.current = None
        if self.stop.is_set() and name in ("train_I", "train_II", "baseline_random", "baseline_farthest"):
            raise MissionStopped(f"stopped during {name} (its checkpoint is kept; a rerun resumes it)")
        result = {**result, "stage_s": round(time.perf_counter() - t, 1)}
        _json(rec, result)
        self.records[name] = result
        self.say(f"[{name}] done in {result['stage_s']:.0f} s")
        self._show(name)
        return result

    def _show(self, name: str) -> None:
        """Put what stage ``name`` made on disk into the live view, if there is one."""
        if self.view is None:
            return
        try:
            if name == "filter":
                cands, probs = self.quality()
                f = json.loads((self.out / "filter.json").read_text())
                self.view.quality(cands.positions, probs, self.cfg.threshold, np.array(f["low"]), np.array(f["outlier"]))
            elif name == "plan":
                body = json.loads((self.out / "plan.json").read_text())
                self.view.plan(body["start"], [CapturePose.from_dict(p, i) for i, p in enumerate(body["poses"])])
            elif name == "exports":
                from plyfile import PlyData

                for model in ("I", "II"):
                    v = PlyData.read(str(self.out / f"pointcloud_{model}.ply"))["vertex"]
                    self.view.point_cloud(model, np.stack([v["x"], v["y"], v["z"]], 1),
                                          np.stack([v["red"], v["green"], v["blue"]], 1).astype(np.uint8))
            self.view.note(f"stage {name} done")
        except (OSError, KeyError, ValueError) as e:  # the view must never stop the mission
            log.warning("live view: %s: %s", name, e)

    # -- the drone

    def _need_link(self, what: str):
        if self.ingest is None:
            raise MissionError(f"{what} needs the drone link (ground session), and none was given")

    def _wait_flight(self, flight_id: str) -> dict:
        self._need_link(f"waiting for flight {flight_id}")
        cfg, ing = self.cfg, self.ingest
        deadline = time.monotonic() + cfg.flight_timeout_s
        last_note = 0.0
        while time.monotonic() < deadline:
            if self.stop.is_set():
                raise MissionStopped(f"stopped while waiting for flight {flight_id}")
            st = ing.statuses.get(cfg.drone_id)
            if st is not None and st.flight_id == flight_id and st.state in ("waiting_plan", "aborted"):
                n = ing.frames(cfg.drone_id, flight_id)
                if n == st.last_seq + 1 and not ing.missing().get((cfg.drone_id, flight_id)):
                    ing.flush()
                    if st.state == "aborted":
                        self.say(f"flight {flight_id} aborted on the drone: {st.message}")
                    if n == 0:
                        raise MissionError(f"flight {flight_id} brought no frames ({st.state}: {st.message})")
                    return {"frames": n, "drone_state": st.state, "drone_message": st.message}
            if time.monotonic() - last_note > 5:
                n = ing.frames(cfg.drone_id, flight_id)
                self.say(f"  waiting for flight {flight_id}: drone {st.state if st else 'not heard yet'}, "
                         f"{n} frames in")
                last_note = time.monotonic()
            time.sleep(0.2)
        raise MissionError(f"flight {flight_id} did not finish within {cfg.flight_timeout_s:.0f} s")

    # -- datasets

    def _roi(self):
        c = self.cfg
        if c.roi_lo is None or c.roi_hi is None:
            return None
        return [list(map(float, c.roi_lo)), list(map(float, c.roi_hi))]

    def _training_set(self, name: str, flights: list[str], extra: Path | None = None) -> Path:
        """A transforms.json under ``train/<name>/`` over ingested flights (and an extra
        folder of frames), with the mission's region of interest."""
        from collections import Counter

        from PIL import Image

        from flynerf.ground.inputfilter import filter_frames

        root = self.out / "train" / name
        root.mkdir(parents=True, exist_ok=True)
        frames, top = [], None
        self.rejected_inputs = Counter()
        sources = [self.out / "data" / self.cfg.drone_id / f for f in flights] + ([extra] if extra else [])
        bodies = [json.loads((src / "transforms.json").read_text()) for src in sources]
        items = [(src, body, f) for src, body in zip(sources, bodies) for f in body["frames"]]
        keep = [True] * len(items)
        if self.cfg.input_filter:  # blurred: against its flight and against the whole training set
            keep, why = filter_frames([np.asarray(Image.open(src / f["file_path"]).convert("RGB"))
                                       for src, _, f in items], groups=[str(src) for src, _, _ in items])
            self.rejected_inputs.update(w for w in why if w)
        for (src, body, f), kept in zip(items, keep):
            if not kept:
                continue
            f = dict(f)
            f["file_path"] = str(Path("../..") / src.relative_to(self.out) / f["file_path"])
            for k in ("fl_x", "fl_y", "cx", "cy", "w", "h", "camera_model", "k1", "k2", "p1", "p2"):
                if k in body and k not in f:
                    f[k] = body[k]
            frames.append(f)
        for body in bodies:
            top = top or {k: v for k, v in body.items() if k != "frames"}
        body = {**(top or {}), "frames": frames}
        for k in ("fl_x", "fl_y", "cx", "cy", "w", "h", "k1", "k2", "p1", "p2"):
            body.pop(k, None)
        if self._roi():
            body["scene_bounds"] = self._roi()
        _json(root / "transforms.json", body)
        return root

    def _arm_budget(self) -> dict:
        """The training budget of flight II and of every baseline: the first of them to train
        (random, while the drone flies plan II; flight II when there are no baselines) trains
        ``steps_II`` steps, or until ``train_s_II`` seconds if that comes first; every other
        one then trains exactly as many steps as it did, with no time limit, so the arms are
        compared at the same optimisation effort. (By time alone, on a shared CPU, one demo's
        flight II and baselines took 240 to 372 steps.)"""
        for name in ("baseline_random", "train_II", "baseline_farthest", "baseline_oracle"):
            if self.records.get(name, {}).get("steps"):
                return {"steps": int(self.records[name]["steps"])}
        return {"steps": self.cfg.steps_II, "seconds": self.cfg.train_s_II}

    def _train(self, name: str, data: Path, seconds: float | None = None, steps: int | None = None,
               warm_from: Path | None = None) -> dict:
        """Train run ``name`` on ``data`` for ``steps`` steps or ``seconds``, whichever budget
        is used first (either may be None, not both)."""
        from flynerf.ground.nerf.data import load_dataset
        from flynerf.ground.nerf.trainer import TrainConfig, Trainer, resume, warm_start, with_grid_res, with_open_sky

        ds = load_dataset(data, holdout_every=0)
        run = self.out / "runs" / name
        dev = self.cfg.device
        cfg = with_open_sky(TrainConfig(seed=self.cfg.seed, device=dev, inner_share=self.cfg.nerf_inner_share),
                            self._open_sky(), self.cfg.horizon_margin_deg, self.cfg.far_ground_m)
        cfg = with_grid_res(cfg, self.cfg.nerf_res)
        cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, sky_profile=sky_cells(self.cfg, self._open_sky())))
        if (run / "config.json").is_file():  # a station killed mid-training: go on from its checkpoint
            tr = resume(run, ds, log=lambda m: None, device=dev)
            self.say(f"  resuming {name} at step {tr.step} ({tr.elapsed_s:.0f} s done)")
        elif warm_from:
            tr = warm_start(warm_from, ds, log=lambda m: None, device=dev)
        else:
            tr = Trainer(ds, cfg, log=lambda m: None)
        info = tr.fit(seconds=seconds, steps=steps, progress=False, checkpoint_dir=run,
                      checkpoint_every_s=30, should_stop=self.stop.is_set)
        return {"run": str(run.relative_to(self.out)), "images": len(ds.train_idx),
                "inputs_rejected": dict(getattr(self, "rejected_inputs", {})), **info}

    def _open_sky(self) -> bool:
        """Whether the NeRFs draw the sky from the environment map (needs a region of interest)."""
        return bool(self.cfg.open_sky and self._roi() is not None)

    def model(self, name: str):
        from flynerf.ground.nerf.trainer import load_run

        return load_run(self.out / "runs" / name, self.cfg.device)[0]

    # -- stages

    def run(self) -> dict:
        c = self.cfg
        from flynerf.ground.nerf.trainer import resolve_device

        resolve_device(c.device)  # a station told to train on a GPU it lacks says so before the flight
        self.stage("flight_I", lambda: self._wait_flight(c.survey_flight))
        self.stage("train_I", lambda: self._train("I", self._training_set("I", [c.survey_flight]), c.train_s_I, c.steps_I))
        self.stage("candidates", self._candidates)
        self.stage("quality", self._quality)
        self.stage("filter", self._filter)
        self.stage("plan", self._plan)
        self.stage("send", self._send)
        if self.truth is not None:
            # while the drone flies the plan: held-out poses and ground truth, flight I's
            # evaluation, and the first baseline (its size is the plan's, known already)
            if c.baselines and c.oracle_baseline:
                self.stage("oracle_map", self._oracle_map)
            self.stage("heldout_poses", self._heldout_poses)
            self.stage("eval_I", lambda: self._eval_model("I"))
            if c.baselines:
                self.stage("baseline_random", lambda: self._baseline("random"))
        self.stage("flight_II", lambda: self._wait_flight(c.plan_id))
        self.stage("train_II", lambda: self._train("II", self._training_set("II", [c.survey_flight, c.plan_id]),
                                                   warm_from=self.out / "runs" / "I", **self._arm_budget()))
        if self.truth is not None:
            self.stage("eval_II", lambda: self._eval_model("II"))
            if c.baselines:
                self.stage("baseline_farthest", lambda: self._baseline("farthest"))
                if c.oracle_baseline:
                    self.stage("baseline_oracle", lambda: self._baseline("oracle"))
                for kind in self._baseline_kinds():
                    self.stage(f"eval_{kind}", lambda kind=kind: self._eval_model(kind))
            self.stage("evaluate", self._evaluate)
        self.stage("exports", self._exports)
        from .report import write_report

        return self.stage("report", lambda: write_report(self))

    def _look_at(self) -> np.ndarray:
        c = self.cfg
        if c.look_at is not None:
            return np.asarray(c.look_at, float)
        if self._roi():
            lo, hi = np.asarray(self._roi())
            return np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2] + 0.25 * (hi[2] - lo[2])])
        return np.asarray(self.model("I").norm.center, float)

    def _candidates(self) -> dict:
        from flynerf.ground.planner import CandidateConfig, OccupancyMap, candidate_grid, nerf_density_fn

        c = self.cfg
        model = self.model("I")
        region = None
        if self._roi():
            lo, hi = np.asarray(self._roi())
            region = (lo - c.occupancy_margin_m, hi + c.occupancy_margin_m)
        occ = OccupancyMap.from_density(nerf_density_fn(model, c.occupancy_cell_m), c.geofence_lo, c.geofence_hi,
                                        c.occupancy_cell_m, c.occupancy_alpha, region=region)
        np.savez_compressed(self.out / "occupancy.npz", lo=occ.lo, cell_m=occ.cell_m, occupied=occ.occupied)
        cc = CandidateConfig(lo=c.geofence_lo, hi=c.geofence_hi, increment_m=c.candidate_increment_m,
                             look_at=tuple(self._look_at()), min_alt_m=c.min_alt_m, clearance_m=c.clearance_m)
        cands = candidate_grid(cc, occ)
        _json(self.out / "candidates.json", {"shape": list(cands.shape), "rejected": cands.rejected,
                                             "index": cands.index.tolist(),
                                             "poses": [p.to_dict() for p in cands.poses]})
        return {"candidates": len(cands), "lattice": list(cands.shape), "rejected": cands.rejected,
                "occupied_cells": int(occ.occupied.sum())}

    def occupancy(self):
        from flynerf.ground.planner import OccupancyMap

        z = np.load(self.out / "occupancy.npz")
        return OccupancyMap.from_occupied(z["lo"], float(z["cell_m"]), z["occupied"])

    def candidates(self):
        from flynerf.ground.planner import Candidates

        body = json.loads((self.out / "candidates.json").read_text())
        poses = [CapturePose.from_dict(p, i) for i, p in enumerate(body["poses"])]
        return Candidates(np.array([p.position_m for p in poses]).reshape(-1, 3), np.array(body["index"]).reshape(-1, 3),
                          tuple(body["shape"]), poses, body["rejected"])

    def intrinsics(self):
        """The camera of flight I (every render of the mission uses it)."""
        if getattr(self, "_intrinsics", None) is None:
            from flynerf.ground.nerf.data import load_dataset

            self._intrinsics = load_dataset(self.out / "train" / "I", holdout_every=0).intrinsics[0]
        return self._intrinsics

    def _quality(self) -> dict:
        from flynerf.ground.planner.quality import score_candidates

        if self.scorer is None:
            raise MissionError("the quality map needs an evaluator model (Scorer)")
        t = time.perf_counter()
        w = self.cfg.coverage_weight
        coverage = None
        if w > 0:
            from flynerf.ground.nerf.data import load_dataset
            from flynerf.ground.planner.coverage import CoverageConfig, ViewCoverage

            ds = load_dataset(self.out / "train" / "I", holdout_every=0)
            coverage = ViewCoverage.from_model(self.model("I"), ds.cam2world, ds.intrinsics,
                                               CoverageConfig(max_angle_deg=self.cfg.coverage_max_angle_deg))
        quality = score_candidates(self.model("I"), self.scorer, self.candidates(), self.intrinsics(), self.out / "quality",
                                   progress=lambda i, n: self.say(f"  rendered {i}/{n} candidates") if i % 50 == 0 else None,
                                   coverage=coverage, coverage_weight=w)
        rows = json.loads((self.out / "quality" / "quality.json").read_text())["candidates"]
        probs = np.array([r["probability"] for r in rows], float)
        sky = getattr(self.scorer, "open_sky_margin_deg", None)
        ground = getattr(self.scorer, "far_ground_m", None)
        share = getattr(self.scorer, "inner_share", None)
        profile = getattr(self.scorer, "sky_profile", None)
        for line in evaluator_notes(self.cfg, self._open_sky(), self._roi() is not None, sky, ground, share, profile):
            self.say(f"  note: {line}")
        out = {"scored": len(quality), "low": int((quality < self.cfg.threshold).sum()),
               "evaluator_open_sky_margin_deg": sky, "evaluator_far_ground_m": ground, "evaluator_inner_share": share,
               "evaluator_sky_profile": profile,
               "mean_probability": float(np.mean(probs)) if len(probs) else None, "coverage_weight": w}
        if coverage is not None and rows:
            out["mean_coverage"] = round(float(np.mean([r["coverage"] for r in rows])), 4)
            out["mean_quality"] = round(float(np.mean(quality)), 4)
        return {**out, "render_and_score_s": round(time.perf_counter() - t, 1)}

    def quality(self):
        from flynerf.ground.planner.quality import load_quality

        return load_quality(self.out / "quality" / "quality.json")

    def _spatial_filter(self, cands, quality):
        """The filter over the candidate lattice (a FilterResult on the lattice)."""
        from flynerf.ground.planner import FilterConfig, spatial_filter

        c = self.cfg
        return spatial_filter(cands.grid(quality), FilterConfig(c.threshold, c.max_jump, c.min_region))

    def _select(self, quality, region, n: int, allowed=None) -> list[int]:
        """Candidates to capture from a quality map and its low regions, at most ``n`` (those
        ``allowed`` only, where a selection looks beyond the low regions)."""
        from flynerf.ground.planner import select_poses

        c = self.cfg
        cands, _ = self.quality()
        return select_poses(quality, region, cands.positions, n, c.pose_spacing_m, within=c.selection,
                            cameras=self._captured_positions([c.survey_flight]), floor=c.blend_floor,
                            share=c.hybrid_share, allowed=allowed)

    def _filter(self) -> dict:
        cands, probs = self.quality()
        r = self._spatial_filter(cands, probs)
        at = tuple(cands.index.T)
        low, outlier, region = r.low[at], r.outlier[at], r.regions[at]
        _json(self.out / "filter.json", {"low": low.tolist(), "outlier": outlier.tolist(), "region": region.tolist()})
        return {"below_threshold": int(r.below[at].sum()), "outliers_disregarded": int(outlier.sum()),
                "low_kept": int(low.sum()), "regions": r.n_regions}

    def _start_position(self) -> np.ndarray:
        """Where the drone is (its telemetry); on the ground, the point above it at the
        minimum altitude, since it takes off straight up."""
        self._need_link("planning from the drone's position")
        deadline = time.monotonic() + 15
        while (t := self.ingest.telemetry.get(self.cfg.drone_id)) is None:
            if time.monotonic() > deadline:
                raise MissionError(f"no telemetry from {self.cfg.drone_id} within 15 s: cannot plan from its position")
            time.sleep(0.1)
        p = np.array(t.position_m, float)
        if not t.in_air:
            p[2] = max(p[2], self.cfg.min_alt_m)  # it takes off straight up first
        return p

    def _origin_lla(self, wait_s: float = 5.0):
        """The world origin's (lat, lon, alt) from the drone's telemetry (None if it has no
        global fix): what the operators' QGroundControl plan is anchored to."""
        deadline = time.monotonic() + wait_s
        while True:
            t = self.ingest.telemetry.get(self.cfg.drone_id) if self.ingest is not None else None
            if t is not None and t.origin_lla is not None:
                return tuple(t.origin_lla)
            if time.monotonic() > deadline:
                return None
            time.sleep(0.1)

    def _plan(self) -> dict:
        from flynerf.ground.planner import Budget, LegChecker, plan_route, write_qgc_plan

        c = self.cfg
        cands, probs = self.quality()
        f = json.loads((self.out / "filter.json").read_text())
        legs = LegChecker(self.occupancy(), np.array([c.geofence_lo, c.geofence_hi], float), margin_m=c.clearance_m)
        start = self._start_position()
        reach = legs.reachable(start, cands.positions)  # the candidates some leg from the drone reaches
        region = np.where(reach, np.array(f["region"], int), 0)
        sel = self._select(probs, region, c.max_extra, allowed=reach)
        if not sel:
            why = (f" ({int(((np.array(f['region']) > 0) & ~reach).sum())} low candidates lie where no leg from the "
                   "drone reaches)" if (np.array(f["region"]) > 0).any() else "")
            raise MissionError("no low-quality region survived the filter: nothing to re-capture "
                               f"(the survey may already be good enough, or the threshold too low){why}")
        budget = Budget(max_poses=c.max_extra, speed_mps=c.speed_mps, battery_s=c.battery_s)
        poses = [cands.poses[i] for i in sel]
        route = plan_route(start, poses, probs[sel], legs, budget, order=c.order)
        if not route.captures:
            raise MissionError(f"no flyable route to any of the {len(sel)} selected poses from {start.round(2).tolist()} "
                               f"(dropped: {route.dropped})")
        other = plan_route(start, poses, probs[sel], legs, budget, order="subsequent" if c.order == "2opt" else "2opt")
        plan_poses = route.poses
        _json(self.out / "plan.json", {"start": start.tolist(), "poses": [p.to_dict() for p in plan_poses],
                                       "candidates": [int(sel[k]) for k in route.captures],
                                       "reachable": reach.tolist()})
        origin = self._origin_lla()
        if origin is not None:
            write_qgc_plan(self.out / "plan.plan", plan_poses, origin, c.speed_mps,
                           geofence=[c.geofence_lo, c.geofence_hi])
        else:
            self.say("  no global position from the drone yet: plan.plan (QGroundControl) not written")
        return {"captures": len(route.captures), "waypoints": len(plan_poses), "path_m": round(route.path_m, 1),
                "unreachable_candidates": int((~reach).sum()),
                "origin_lla": list(origin) if origin is not None else None,
                "flight_s": round(route.flight_s, 1), "dropped": route.dropped, "order": c.order,
                f"path_m_{'subsequent' if c.order == '2opt' else '2opt'}": round(other.path_m, 1)}

    def _send(self) -> dict:
        from flynerf.ground.plansend import make_plan, send_plan

        self._need_link("sending the plan")
        c = self.cfg
        body = json.loads((self.out / "plan.json").read_text())
        poses = [CapturePose.from_dict(p, i) for i, p in enumerate(body["poses"])]
        plan = make_plan(c.drone_id, c.plan_id, c.plan_seq, c.station_id, poses, c.speed_mps, key=self.plan_key)
        reply = send_plan(self.session, plan, timeout_s=20)
        if not reply.accepted:
            raise MissionError(f"the drone refused the plan: {reply.reason}")
        return {"accepted": True, "reason": reply.reason, "signed": self.plan_key is not None}

    # -- simulation: evaluation and baselines

    def _captured_positions(self, flights: list[str]) -> np.ndarray:
        pos = []
        for f in flights:
            p = self.out / "data" / self.cfg.drone_id / f / "transforms.json"
            if p.is_file():
                pos += [np.array(fr["transform_matrix"])[:3, 3] for fr in json.loads(p.read_text())["frames"]]
        return np.array(pos).reshape(-1, 3)

    def _baseline_kinds(self) -> tuple[str, ...]:
        return ("random", "farthest") + (("oracle",) if self.cfg.baselines and self.cfg.oracle_baseline else ())

    def _baseline_selection(self, kind: str) -> list[int]:
        """Candidate indices of a baseline, among those a leg from the drone reaches (as the
        plan's are): as many as the plan captures, at random, by
        farthest-point coverage of the candidate set (seeded away from the survey), or — the
        oracle — chosen as the plan's were, by the same filter and selection, from the true
        quality map (at most as many: its filter may keep fewer low candidates)."""
        c = self.cfg
        n = self.records["plan"]["captures"]
        cands, _ = self.quality()
        reach = np.asarray(json.loads((self.out / "plan.json").read_text()).get("reachable", [True] * len(cands)), bool)
        pool = np.flatnonzero(reach)  # the candidates the plan could choose from: a leg from the drone reaches them
        n = min(n, len(pool))
        if kind == "random":
            return [int(i) for i in np.random.default_rng(c.seed + 1).choice(pool, size=n, replace=False)]
        if kind == "oracle":
            q = np.array([r["quality"] for r in json.loads((self.out / "quality" / "oracle.json").read_text())["candidates"]])
            return self._select(q, np.where(reach, self._spatial_filter(cands, q).regions[tuple(cands.index.T)], 0), n,
                                allowed=reach)
        if kind != "farthest":
            raise ValueError(f"unknown baseline {kind!r}")
        from flynerf.ground.planner import farthest_point

        return [int(pool[k]) for k in farthest_point(cands.positions[pool], n, self._captured_positions([c.survey_flight]))]

    def _oracle_map(self) -> dict:
        """The true quality map (simulation only): every candidate's flight-I render, as the
        quality map stored it, against the ground truth, through :func:`truth_quality` with
        its threshold at ``oracle_at_db`` (None: where as many candidates fall under it as the
        map has under its own); ``quality/oracle.json``."""
        from PIL import Image
        from scipy.stats import spearmanr

        from flynerf.ground.metrics import psnr, ssim

        from .simtruth import matched_at_db, truth_quality

        body = json.loads((self.out / "quality" / "quality.json").read_text())
        intr = self.intrinsics()
        rows = []
        for r in body["candidates"]:
            img = np.asarray(Image.open(self.out / "quality" / r["render"]).convert("RGB"), np.float32) / 255.0
            gt = self.truth.render(CapturePose.from_dict(r["pose"], r["i"]), intr)
            rows.append({"i": r["i"], "psnr": round(psnr(img, gt), 4), "ssim": round(ssim(img, gt), 5)})
        true_psnr = np.array([r["psnr"] for r in rows], float)
        mapped = np.array([r.get("quality", r["probability"]) for r in body["candidates"]], float)
        c = self.cfg
        low_in_map = int((mapped < c.threshold).sum())
        at_db = c.oracle_at_db
        if at_db is None:  # as many low as the map has
            at_db = matched_at_db(true_psnr, low_in_map) if len(rows) else 20.0
        q = truth_quality(true_psnr, c.threshold, at_db=at_db)
        for r, v in zip(rows, q):
            r["quality"] = float(v)
        _json(self.out / "quality" / "oracle.json", {"rule": "truth_quality(psnr, threshold, at_db)", "at_db": at_db,
                                                     "candidates": rows})
        rho = spearmanr(mapped, true_psnr).statistic if len(rows) > 2 else float("nan")
        return {"candidates": len(rows), "low": int((q < c.threshold).sum()), "low_in_map": low_in_map,
                "at_db": round(float(at_db), 3),
                "map_spearman_psnr": round(float(rho), 3), "psnr_q10": round(float(np.quantile(true_psnr, 0.1)), 3)
                if len(rows) else None}

    def _heldout_poses(self) -> dict:
        """Held-out poses far from every pose any arm trains on: the survey, the plan and
        both baselines' extra poses."""
        c = self.cfg
        cands, _ = self.quality()
        plan = json.loads((self.out / "plan.json").read_text())
        used = [self._captured_positions([c.survey_flight]), np.array([p["position_m"] for p in plan["poses"]])]
        for kind in self._baseline_kinds():
            used.append(cands.positions[self._baseline_selection(kind)])
        used = np.concatenate([u.reshape(-1, 3) for u in used])
        poses = self.truth.heldout_poses(c.eval_poses, np.array([c.geofence_lo, c.geofence_hi]), self._look_at(),
                                         used, c.eval_min_distance_m, c.min_alt_m, c.seed + 1000)
        rng = np.random.default_rng(c.seed + 7)
        cidx = np.sort(rng.choice(len(cands), size=min(c.candidate_eval_max, len(cands)), replace=False))
        intr = self.intrinsics()
        sets = {"heldout": poses, "candidates": [cands.poses[i] for i in cidx]}
        (self.out / "eval").mkdir(parents=True, exist_ok=True)
        for name, ps in sets.items():
            rgbd = [self.truth.render_rgbd(p, intr) for p in ps]
            np.save(self.out / "eval" / f"gt_{name}.npy", np.stack([rgb for rgb, _ in rgbd]).astype(np.float16))
            if name == "heldout":  # the report's far-error figures are the held-out views'
                np.save(self.out / "eval" / "gt_heldout_depth.npy", np.stack([d for _, d in rgbd]).astype(np.float16))
        _json(self.out / "eval" / "heldout_poses.json", {"poses": [p.to_dict() for p in poses]})
        _json(self.out / "eval" / "candidate_poses.json", {"index": cidx.tolist(),
                                                           "poses": [cands.poses[i].to_dict() for i in cidx]})
        return {"poses": len(poses), "candidate_poses": len(cidx)}

    def _baseline(self, kind: str) -> dict:
        """The same number of extra images as the plan, at the baseline's poses, rendered by
        the sim camera, trained the same way as flight II (from flight I's model, the same
        budget: :meth:`_arm_budget`)."""
        c = self.cfg
        sel = self._baseline_selection(kind)
        cands, _ = self.quality()
        folder = None
        if sel:  # (the oracle's true map may hold no low region)
            folder = self.out / "baselines" / kind
            self.truth.capture_dataset([cands.poses[i] for i in sel], self.intrinsics(), folder)
        data = self._training_set(kind, [c.survey_flight], extra=folder)
        info = self._train(kind, data, warm_from=self.out / "runs" / "I", **self._arm_budget())
        return {**info, "extra_images": len(sel), "candidates": sel}

    def _eval_model(self, name: str) -> dict:
        """Render ``name`` at the held-out poses (and, for flights I and II, at the candidate
        poses) and compare with the ground truth."""
        from PIL import Image

        from flynerf.ground.metrics import psnr, ssim
        from flynerf.ground.nerf.render import render_view
        from flynerf.shared.geometry import cam2world_from_yaw_pitch
        from flynerf.shared.survey import load_poses

        from .simtruth import far_error

        intr = self.intrinsics()
        m = self.model(name)
        res = {}
        renders = self.out / "eval" / "renders"
        renders.mkdir(parents=True, exist_ok=True)
        for set_name in ("heldout", "candidates") if name in ("I", "II") else ("heldout",):
            poses = load_poses(self.out / "eval" / f"{'heldout' if set_name == 'heldout' else 'candidate'}_poses.json")
            gts = np.load(self.out / "eval" / f"gt_{set_name}.npy").astype(np.float32)
            dpath = self.out / "eval" / f"gt_{set_name}_depth.npy"
            depths = np.load(dpath).astype(np.float32) if dpath.is_file() else [None] * len(gts)  # none: candidates, older folders
            rows = []
            for k, (p, g, dep) in enumerate(zip(poses, gts, depths)):
                v = render_view(m, cam2world_from_yaw_pitch(p.position_m, p.yaw_deg, p.pitch_deg), intr).rgb
                rows.append({"psnr": psnr(v, g), "ssim": ssim(v, g)})
                if dep is not None:
                    share, pixels = far_error(v, g, dep, self.cfg.far_m)
                    rows[-1].update(far_error=round(share, 4), far_pixels=round(pixels, 4))
                if k < 6:
                    Image.fromarray((v * 255 + 0.5).astype(np.uint8)).save(renders / f"{set_name}_{k}_{name}.png")
                    if not (renders / f"{set_name}_{k}_gt.png").is_file():
                        Image.fromarray((np.clip(g, 0, 1) * 255 + 0.5).astype(np.uint8)).save(renders / f"{set_name}_{k}_gt.png")
            _json(self.out / "eval" / f"views_{set_name}_{name}.json", rows)
            res[f"{set_name}_psnr_mean"] = round(float(np.mean([r["psnr"] for r in rows])), 3)
            self.say(f"  {set_name} {name}: mean PSNR {res[f'{set_name}_psnr_mean']:.2f} dB")
        return res

    def _evaluate(self) -> dict:
        """Gather every model's per-view metrics into ``eval/metrics.json``."""
        views = {}
        for f in sorted((self.out / "eval").glob("views_*_*.json")):
            set_name, model = f.stem.split("_", 2)[1:]
            views[f"{set_name}/{model}"] = json.loads(f.read_text())
        cidx = json.loads((self.out / "eval" / "candidate_poses.json").read_text())["index"]
        _json(self.out / "eval" / "metrics.json", {"candidate_index": cidx, "views": views})
        return {"sets": sorted(views)}

    def _exports(self) -> dict:
        from flynerf.ground.nerf.data import load_dataset
        from flynerf.ground.nerf.export import mesh, point_cloud, write_mesh, write_point_cloud

        res = {}
        for name in ("I", "II"):
            m = self.model(name)
            ds = load_dataset(self.out / "train" / name, holdout_every=0)
            pts, cols = point_cloud(m, ds, max_points=60_000)
            write_point_cloud(self.out / f"pointcloud_{name}.ply", pts, cols)
            res[f"points_{name}"] = len(pts)
        try:
            v, f, col = mesh(self.model("II"))
            write_mesh(self.out / "mesh_II.ply", v, f, col)
            res["mesh_faces_II"] = len(f)
        except ValueError as e:
            res["mesh_error"] = str(e)
        return res
