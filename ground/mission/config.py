"""What a mission does, and the quick / default / full presets of the demo.

Each field says what it is and why its default in a clause; the runs behind the defaults are
in ``docs/experiments/`` (one file per question).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from flynerf.ground.nerf.model import ModelConfig
from flynerf.ground.nerf.sampler import SamplerConfig
from flynerf.ground.nerf.config import TrainConfig
from flynerf.ground.planner.route import WITHIN
from flynerf.ground.settings import replaced
from flynerf.shared.energy import EnergyModel

__all__ = ["MissionConfig", "MISSION_NERF", "PRESETS", "preset", "place", "keep_out_boxes"]

#: the mission's NeRF recipe: the engine's, with the region of interest given 0.85 of the grid
#: (inner-share.md), the open sky with a 3-degree horizon margin and the far ground from 40 m
#: (open-sky.md) and a sky profile of 8 cells (sky-profile.md)
MISSION_NERF = TrainConfig(inner_share=0.85, model=ModelConfig(
    sky_profile=8, sampler=SamplerConfig(open_sky=True, horizon_margin_deg=3.0, far_ground_m=40.0)))


def _whole(name: str, v, lo: int, hi: int | None = None, what: str = "") -> None:
    if isinstance(v, bool) or not isinstance(v, int) or v < lo or (hi is not None and v > hi):
        raise ValueError(f"{name} must be a whole number{what}, got {v!r}")


#: the quality map's settings by the evaluator's kind, where MissionConfig leaves them (None) to the evaluator
#: (docs/experiments/map-filter.md)
MAP_BY_EVALUATOR = {"paper": {"coverage_weight": 0.75}, "evidence": {"coverage_weight": 0.5}}


def _within(name: str, v, lo: float, hi: float, what: str, open_lo=False, open_hi=False) -> None:
    if not ((lo < v if open_lo else lo <= v) and (v < hi if open_hi else v <= hi)):
        raise ValueError(f"{name} must lie in {'(' if open_lo else '['}{lo:g}, {hi:g}{')' if open_hi else ']'}"
                         f"{what}, got {v!r}")


@dataclass(frozen=True)
class MissionConfig:
    drone_id: str = "drone1"
    station_id: str = "ground1"
    survey_flight: str = "survey"
    plan_id: str = "plan1"
    plan_seq: int | None = None
    """the plan's sequence number, above every one the drone accepted (None: the next from the
    station's plan counter, :class:`~flynerf.ground.plansend.PlanCounter`)"""
    plan_counter: str | None = None
    """the file the station's plan counter lives in (None: ``$XDG_STATE_HOME/flynerf/plan_seq.json``)"""
    # where the drone may fly and what to reconstruct (world ENU metres; in simulation, the scene's)
    geofence_lo: tuple[float, float, float] = (-16.0, -16.0, 1.5)
    geofence_hi: tuple[float, float, float] = (16.0, 16.0, 14.0)
    roi_lo: tuple[float, float, float] | None = None  #: region of interest (default: the cameras' focus)
    roi_hi: tuple[float, float, float] | None = None
    look_at: tuple[float, float, float] | None = None  #: candidates face it (default: the ROI centre)
    keep_out: tuple[float, ...] = ()
    """boxes no plan may enter, six numbers each (x0,y0,z0,x1,y1,z1, world ENU metres): occupied
    for the planner, as the drone's own ``--keep-out`` boxes are refused by it"""
    # NeRF (docs/experiments/training-budget.md, grid-resolution.md, inner-share.md, open-sky.md, sky-profile.md)
    nerf: TrainConfig = MISSION_NERF
    """the recipe every NeRF of the mission trains with (``--set nerf.model.sky_profile=8``); its
    seed is the mission's, and its open sky and sky profile need a region of interest"""
    steps_I: int | None = 1000
    """flight I's training budget in steps (None: by time alone); steps, so that a seed's mission
    comes out the same on a quiet machine and a busy one"""
    train_s_I: float = 180.0
    """flight I's time limit, s; the steps come first at the slowest speed measured (trained
    during the survey: the limit after it, on top of the seconds spent while it flew)"""
    steps_II: int | None = 350
    """the first arm's budget in steps (every later arm trains as many); what 60 s used to buy"""
    train_s_II: float = 90.0  #: the first arm's time limit, s
    seed: int = 0  #: seeds the mission's NeRFs (their ``nerf.seed``) and what else it draws
    input_filter: bool = True
    """drop blurred / badly exposed frames before training (:mod:`flynerf.ground.inputfilter`)"""
    # candidates, quality map and filter (docs/experiments/coverage-weight.md, selection.md)
    candidate_increment_m: float = 4.0
    """the candidate lattice's spacing, m; 3 m planned no better at twice the map's time"""
    min_alt_m: float = 2.0
    clearance_m: float = 1.5  #: a candidate and a leg keep this far from the NeRF's obstacles, m
    occupancy_cell_m: float = 0.5
    occupancy_alpha: float = 0.5  #: a cell is an obstacle where a step through it is this opaque
    occupancy_margin_m: float = 1.0  #: obstacles are looked for in the region of interest grown by this
    coverage_weight: float | None = None
    """quality = (1 - w) x the evaluator's probability + w x view coverage (0: the evaluator alone,
    the paper's map); None: by the evaluator (:data:`MAP_BY_EVALUATOR`), 0.75 for the paper's CNN
    (which alone misreads scenes unlike its training data, docs/experiments/coverage-weight.md)
    and 0.5 for the evidence model (alone it ranks better, but on courtyard the plans it made
    trailed farthest point where the blend's led it: docs/experiments/map-filter.md)"""
    coverage_max_angle_deg: float | None = None
    """view coverage counts a view only within this angle of the candidate's direction (None: any);
    a better map, no better plan"""
    threshold: float = 0.7  #: below it a candidate is low quality (the paper's)
    max_jump: float = 0.4  #: a candidate this far from its neighbours' median is an outlier, disregarded
    min_region: int = 2  #: low regions smaller than this many candidates are dropped
    # plan
    max_extra: int = 16  #: captures in the plan at most
    pose_spacing_m: float = 6.0  #: captures in one region keep this apart, m (halved when they do not fit)
    selection: str = "hybrid"
    """'hybrid': ``hybrid_share`` of the budget from the low regions, worst first, the rest by
    farthest point over every reachable candidate; 'worst': the low regions alone"""
    hybrid_share: float = 0.75  #: 'hybrid': the share picked as 'worst' does (12 of 16)
    speed_mps: float = 5.0
    order: str = "2opt"
    """'2opt' (nearest neighbour, then 2-opt) or 'subsequent' (the paper's order, the report's comparison)"""
    energy: EnergyModel = EnergyModel()
    """the drone's battery: hover time on a full one, the cost of a metre flown, the reserve kept to
    return and land (``--set energy.full_s=900``); the plan's budget is the charge its telemetry
    reports above the reserve, as the drone's own check of the plan is"""
    # waiting on the drone
    flight_timeout_s: float = 900.0
    flights: int = 2
    """1: the drone holds after its survey (its agent started with ``--hold-for-plan``) and the
    plan reaches it in the air, the captures flown on the same battery; 2: it lands, and takes
    off again for the plan (the paper's mission)"""

    train_during_survey: bool = True
    """with ``flights`` 1 and a region of interest: flight I's NeRF starts on the survey's first
    frames and takes each new one as it is ingested, its steps paced by the frames in over the
    survey's planned captures (docs/experiments/train-during-survey.md)"""
    grow_every_frames: int = 3  #: new frames between two growths of the running NeRF
    survey_start_share: float = 0.5
    """the running NeRF starts once this share of the survey's planned captures is in (2 frames
    at least): its first steps on a few neighbouring views leave fog that the later frames,
    trained at a decayed learning rate, do not clear"""
    survey_share: float = 0.85
    """the share of flight I's budget (steps and seconds) spent while the survey flies, paced by its
    frames; the rest trains on every survey frame once it is in. 0.85, not 0.7: steps move to where
    the cores idle, for 0.1 dB of flight I (docs/experiments/one-flight-wall-time.md)"""
    survey_lr_ramp: float = 1.0
    """while the survey flies, the running NeRF's grid learning rates are scaled by (frames in /
    planned captures) to this power: the first few neighbouring views move the grid less"""
    survey_hold_finest: bool = True
    """the grid's finest level waits for the survey's last frame: frames that arrive late then
    train coarse to fine, as the first did"""
    plan_at_survey_end: bool = True
    """with a NeRF trained during the survey: the candidates, quality map and plan come from it as
    it stands when the survey's last frame is in (kept as ``runs/I_plan``), and flight I's NeRF
    trains the rest of its budget while the drone flies the plan, so the hover is the quality
    map's time alone; off, the plan waits for the whole budget (docs/experiments/plan-at-survey-end.md)"""
    resume_survey_run: bool = True
    """on: train_I goes on from the run grown during the survey; off: flight I's NeRF trains anew
    on the whole survey, as in two flights, and the grown run serves the plan alone"""
    survey_lr_restart: bool = True
    """resuming a grown run (flight I's after the survey, flight II's after the captures): its
    learning-rate decay starts again over the steps left once every frame is in, so the views that
    came last are trained at the full rate"""
    grow_during_captures: bool = True
    """with ``flights`` 1, a region of interest and no comparison arm trained before it: flight II's
    NeRF starts from flight I's on the plan's first capture and takes each new one as it is
    ingested, so that the drone's landing finds most of its steps done
    (docs/experiments/one-flight-wall-time.md); otherwise it trains once the drone is down"""
    captures_share: float = 0.85
    """the share of flight II's budget spent while the drone flies the plan, paced by its captures"""

    def __post_init__(self):
        _whole("grow_every_frames", self.grow_every_frames, 1)
        _within("survey_share", self.survey_share, 0.0, 1.0, " of flight I's budget")
        _within("captures_share", self.captures_share, 0.0, 1.0, " of flight II's budget")
        _within("survey_start_share", self.survey_start_share, 0.0, 1.0, " of the survey's planned captures")
        _within("survey_lr_ramp", self.survey_lr_ramp, 0.0, float("inf"), " (0: the full learning rate from the first frame)",
                open_hi=True)
        if self.flights not in (1, 2):
            raise ValueError(f"flights must be 1 (hold after the survey) or 2 (land between), got {self.flights!r}")
        if self.nerf.seed != TrainConfig().seed:
            raise ValueError("nerf.seed: the mission's NeRFs take the mission's seed (--seed, or seed)")
        for name in ("steps_I", "steps_II"):
            v = getattr(self, name)
            if v is not None:
                _whole(name, v, 1, what=" of steps >= 1, or None to train by time alone")
        for name in ("train_s_I", "train_s_II"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be a positive number of seconds, got {getattr(self, name)!r}")
        if self.coverage_weight is not None:
            _within("coverage_weight", self.coverage_weight, 0.0, 1.0, " (0 = the evaluator alone), or None for the "
                    "evaluator's own")
        _within("max_jump", self.max_jump, 0.0, 1.0, " (1: no jump rule)", open_lo=True)
        if self.selection not in WITHIN:
            raise ValueError(f"selection must be one of {', '.join(map(repr, WITHIN))}, got {self.selection!r}")
        if self.order not in ("2opt", "subsequent"):
            raise ValueError(f"order must be '2opt' or 'subsequent', got {self.order!r}")
        if self.coverage_max_angle_deg is not None:
            _within("coverage_max_angle_deg", self.coverage_max_angle_deg, 0.0, 180.0,
                    " degrees, or None for any direction", open_lo=True)
        _within("hybrid_share", self.hybrid_share, 0.0, 1.0, " (1 = 'worst' alone)")
        k = self.keep_out
        if len(k) % 6 or any(k[i + j] >= k[i + j + 3] for i in range(0, len(k), 6) for j in range(3)):
            raise ValueError(f"keep_out takes boxes of six numbers, x0,y0,z0,x1,y1,z1 with each low below its high, got {k!r}")
        if not 0.0 < self.threshold < 1.0:
            raise ValueError(f"threshold is a probability in (0, 1), got {self.threshold}")

    def for_evaluator(self, kind: str) -> "MissionConfig":
        """This config with the map settings it leaves to the evaluator (None) set for an
        evaluator of ``kind`` ('paper' or 'evidence': :data:`MAP_BY_EVALUATOR`)."""
        if kind not in MAP_BY_EVALUATOR:
            raise ValueError(f"unknown evaluator kind {kind!r}: {' or '.join(map(repr, MAP_BY_EVALUATOR))}")
        unset = {k: v for k, v in MAP_BY_EVALUATOR[kind].items() if getattr(self, k) is None}
        return replace(self, **unset) if unset else self


PRESETS = {
    "quick": dict(steps_I=400, train_s_I=60.0, steps_II=150, train_s_II=40.0, candidate_increment_m=5.0, max_extra=10),
    "default": {},
    "full": dict(steps_I=2400, train_s_I=360.0, steps_II=900, train_s_II=220.0, candidate_increment_m=3.0, max_extra=24),
}


def preset(name: str, **overrides) -> MissionConfig:
    """The ``name`` preset with ``overrides`` (a dict for a nested config changes its fields)."""
    if name not in PRESETS:
        raise ValueError(f"unknown quality preset {name!r}: choose from {', '.join(PRESETS)}")
    return replaced(MissionConfig(), {**PRESETS[name], **overrides})


def keep_out_boxes(flat) -> list[tuple[tuple[float, ...], tuple[float, ...]]]:
    """``keep_out``'s six numbers a box as (lo, hi) corner pairs."""
    return [(tuple(flat[i:i + 3]), tuple(flat[i + 3:i + 6])) for i in range(0, len(flat), 6)]


def place(geofence=None, roi=None, look_at=None) -> dict:
    """MissionConfig fields for where a mission flies from the command line's geofence / roi (6
    numbers: the low corner, then the high one) and look-at; those not given are left out."""
    kw = {}
    if geofence:
        kw.update(geofence_lo=tuple(geofence[:3]), geofence_hi=tuple(geofence[3:]))
    if roi:
        kw.update(roi_lo=tuple(roi[:3]), roi_hi=tuple(roi[3:]))
    if look_at:
        kw.update(look_at=tuple(look_at))
    return kw
