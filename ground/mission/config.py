"""What a mission does, and the quick / default / full presets of the demo."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

__all__ = ["MissionConfig", "PRESETS", "preset", "place"]


@dataclass(frozen=True)
class MissionConfig:
    drone_id: str = "drone1"
    station_id: str = "ground1"
    survey_flight: str = "survey"
    plan_id: str = "plan1"
    plan_seq: int = 1
    # where the drone may fly and what to reconstruct (world ENU; in simulation, the scene's)
    geofence_lo: tuple[float, float, float] = (-16.0, -16.0, 1.5)
    geofence_hi: tuple[float, float, float] = (16.0, 16.0, 14.0)
    roi_lo: tuple[float, float, float] | None = None  #: region of interest (default: cameras' focus)
    roi_hi: tuple[float, float, float] | None = None
    look_at: tuple[float, float, float] | None = None  #: candidates face it (default: the ROI centre)
    # NeRF
    device: str = "cpu"
    """where the station trains and renders: cpu, cuda or cuda:N (``--set device=cuda``)"""
    steps_I: int | None = 1000
    """flight I's training budget in steps, stopped early at ``train_s_I`` seconds (None: by
    time alone). Steps, so that a seed's mission comes out the same on a quiet machine and a
    busy one: trained 100 s, the same survey (courtyard s0) took 685 steps in one run and 1112
    in another, and its held-out 10% PSNR rise from I to II read +2.38 dB in one and +0.87
    in the other. A quiet 2-core CPU does 1000 in 86 s (tower_yard s1), 90 s (monument s2)
    and 99 s (courtyard s0); 1459 on tower_yard s1 planned no better (flight II 13.65 against
    13.995 dB held-out 10% PSNR, one run each, before the input filter's fix). On a slower day
    (the CI suite 15 min instead of 12) tower_yard took 120 s and courtyard reached the cap at
    884 steps; with the gradient scatter in parallel, courtyard's 1000 took 128 s that day."""
    nerf_res: int = 160
    """the NeRF grid's vertices per axis at the end of its schedule; the two coarser levels it
    starts from are 0.3 and 0.6 of it (the engine's default: 48 / 96 / 160,
    :attr:`flynerf.ground.nerf.field.FieldConfig.res_schedule`). Every arm of a mission uses it.
    Flight I retrained 1000 steps on the default demos' surveys (session 28), held-out 10% /
    mean PSNR at 160 against 224: courtyard s0 19.69 / 24.62 against 19.80 / 24.37, tower_yard
    s1 15.85 / 23.01 against 15.21 / 22.22, monument s2 15.99 / 17.54 against 16.82 / 18.75
    (256: 16.83 / 19.00), in 82-84 s against 133-165 s. Monument's checkered ground is finer
    than the 160 grid's cells (its worst views from above render it grey); on the other two the
    finer grid, from 40 views, fits them worse. The whole monument s2 mission at 224 (flight I
    retrained, the plan redone; against 160 with the same code): held-out 10% PSNR I 16.94, II
    18.79, random 19.10, farthest 18.97 against 15.99 / 17.43 / 17.65 / 17.55 — every arm
    better by 1-1.5 dB, the rise +1.86 against +1.44, the plan still behind both baselines, and
    443 s from flight I's images on (about 550 s for the whole demo, against 375 s at 160).
    160 stays the default."""
    nerf_inner_share: float = 0.85
    """the share of the NeRF grid's vertices, along each axis, given to the region of interest;
    the contracted world beyond it — the ground out to ``far_ground_m``, whatever stands
    there — gets the rest (:attr:`flynerf.ground.nerf.model.SceneNorm.inner_share`; 0.5 is
    mip-NeRF 360's contraction, the engine's default). Every arm of a mission uses it. With
    the open sky and the far ground the shell beyond the box holds little, so 0.85 gives the
    box 136 of the 160 vertices instead of 80, at the same step length in the scene. Flight I
    retrained 1000 steps on the default demos' surveys (session 29), held-out 10% / mean PSNR,
    0.5 -> 0.75: courtyard s0 19.69 / 24.62 -> 20.48 / 24.92, tower_yard s1 15.85 / 23.01 ->
    15.77 / 23.38, monument s2 15.99 / 17.54 -> 17.28 / 19.52 dB (its checkered ground
    resolves, as at ``nerf_res`` 224, in 81 s instead of 133-165 s). The full default demos,
    held-out 10% PSNR I / II / random / farthest (rise; leads over random / farthest; wall):

    * 0.5: courtyard 19.69 / 23.33 / 20.32 / 21.71 (+3.64; +3.01 / +1.62; 370 s), tower_yard
      15.85 / 24.05 / 21.61 / 23.56 (+8.19; +2.44 / +0.49; 399 s), monument 15.99 / 17.43 /
      17.65 / 17.55 (+1.44; -0.22 / -0.13; 420 s);
    * 0.75: courtyard 20.48 / 23.21 / 21.61 / 21.87 (+2.73; +1.60 / +1.34; 423 s), tower_yard
      15.77 / 24.46 / 21.79 / 23.75 (+8.69; +2.67 / +0.71; 396 s), monument 17.28 / 19.56 /
      19.36 / 19.58 (+2.29; +0.20 / -0.02; 442 s);
    * 0.85: courtyard 19.84 / 23.56 / 21.32 / 21.88 (+3.72; +2.25 / +1.68; 471 s), tower_yard
      15.68 / 24.43 / 21.78 / 23.92 (+8.75; +2.65 / +0.51; 471 s), monument 17.15 / 19.85 /
      19.55 / 19.87 (+2.70; +0.30 / -0.02; 418 s).

    0.85 is the one share at which the 10% quantile rises by 2.5 dB on all three; 0.75 and 0.85
    differ by about the demos' own noise (0.3 dB: held-out poses depend on every arm's
    captures). Every arm's mean PSNR and SSIM rose over 0.5 on every scene (flight II at 0.85:
    27.21 / 28.03 / 21.65 dB against 26.79 / 27.28 / 19.25; monument's SSIM 0.533 -> 0.705); the
    finer box touches more vertices a step (courtyard's flight I 1000 steps: 69 / 92 / 116 s at
    0.5 / 0.75 / 0.85). With 2 of the finer voxels a step instead of the preset's length (0.75)
    the demos ran 60-80 s longer and courtyard's plan led farthest point by only +0.64."""
    train_s_I: float = 180.0
    """flight I's time limit (with ``steps_I``: the steps come first). 180 s since session 23
    (150 before): on a slow day here courtyard s0's 1000 steps reached 150 s at 929 steps and
    printed other numbers than the same seed an hour earlier (held-out 10% PSNR of flight II
    21.06 against 20.90); 180 s leaves the steps first at the slowest speed measured (1000 in
    ~160 s) and costs a quiet machine nothing"""
    steps_II: int | None = 350
    """the first arm's training budget in steps (random, which trains while the drone flies
    plan II; with no baselines, flight II), stopped early at ``train_s_II`` seconds; every
    other arm then trains exactly as many steps as it did (:meth:`Mission._arm_budget`). 350
    is what 60 s gave, 311 to 448 steps, before the budget was in steps"""
    train_s_II: float = 90.0
    """the first arm's time limit (with ``steps_II``). Measured by time alone, 80 s against 60 s
    on the three default demos from the same flight I (held-out 10% PSNR; rise from I, lead
    over random / farthest): courtyard s0 +2.34 +1.65/+2.42 against +2.50 +1.58/+2.53,
    tower_yard s1 +4.17 +3.15/+0.85 against +4.48 +3.10/+0.62, monument s2 +2.48 +0.80/+0.61
    against +2.33 +0.59/+0.32: flight II moves by -0.14 to +0.31 dB, the baselines by as much
    or more, so the arms' budget stayed at about 60 s worth of steps"""
    open_sky: bool = True
    """with a region of interest: nothing but sky above its top outside it, so the NeRF's
    environment map shows the sky (SamplerConfig.open_sky; the world frame is z-up ENU), and
    with ``far_ground_m`` the ground far out is the NeRF's far-ground texture. **On by default
    since session 22**, with the far ground at 40 m: every arm of every default demo is then
    better than with the fog (held-out 10% PSNR I / II / random / farthest, default preset,
    on / off): courtyard s0 19.55 / 20.90 / 20.28 / 20.78 against 17.67 / 18.97 / 18.04 /
    17.89; tower_yard s1 15.87 / 23.58 / 20.54 / 23.36 against 12.99 / 17.34 / 14.28 /
    17.67; monument s2 15.97 / 17.27 / 17.60 / 17.08 against 14.31 / 16.84 / 16.05 / 16.24.
    The rise from flight I is smaller where flight I gains most (courtyard +1.35, tower_yard
    +7.71, monument +1.30 against +1.30 / +4.35 / +2.53), and the plan's lead over the
    baselines is no larger (random +0.62 / +3.04 / -0.33, farthest +0.12 / +0.22 / +0.19,
    against +0.93 / +3.06 / +0.79 and +1.08 / -0.33 / +0.60): a map 2-6 dB better for every
    arm was kept over a lead that missed its target either way. The shipped evaluator was
    still trained on renders with the fog (its model card says so; one trained on renders
    with the open sky and the far ground ranks the candidates far better and planned worse on
    two demos of three, session 23: see the card). ``--set open_sky=false`` is the fog. Its
    history, off by default until then:
    Measured on courtyard (flight I retrained on the same survey, same held-out poses):
    held-out 10% PSNR 17.82 -> 18.65 dB, mean 21.96 -> 22.37 dB. But in the demos (default
    preset, seeds 0/1/2) the evaluator's ranking of clean-sky renders sent the plan
    elsewhere and its lead over the random and farthest-point baselines went (courtyard II
    18.92 vs random 19.66 dB; monument 16.89 vs 16.56 and 17.16 dB). Turn it on
    (``--set open_sky=true``) with an evaluator trained on open-sky renders.
    Measured again with the sky from the horizon up (SamplerConfig.sky_from_horizon; before
    it, the sky near the horizon was still fog, and was 75-88 % of the squared error of the
    worst held-out views) and the coverage blend, same seeds, held-out 10% PSNR on / off:
    tower_yard s1 I 14.29 / 12.98, II 15.91 / 15.73, random 15.51 / 14.03, farthest
    15.99 / 15.24; courtyard s0 I 19.09 / 17.76, II 20.22 / 19.33, random 20.29 / 18.16,
    farthest 19.46 / 17.62; monument s2 I 13.38 / 14.34, II 17.03 / 17.10, random 16.19 /
    16.22, farthest 15.71 / 17.02. Every baseline gains, flight II little (its low captures
    had taught the grid that sky already): the plan's lead over the baselines shrinks, and
    the flight-II map itself is better on two scenes of three. Still off by default.
    Measured again with 160 held-out poses and the band just under the horizon left to the
    environment map too (``horizon_margin_deg`` 3; before it, that band was grey fog and most
    of the worst views' error), held-out 10% PSNR off / on: courtyard s0 I 17.80 / 19.77,
    II 18.79 / 21.10, random 18.68 / 21.11, farthest 17.67 / 20.63; tower_yard s1 I 12.99 /
    15.21, II 16.96 / 18.68, random 13.90 / 18.30, farthest 16.29 / 18.52; monument s2 I
    14.22 / 16.37, II 16.93 / 16.73, random 15.83 / 17.52, farthest 16.22 / 17.34. Flight
    II's map gains 2.3 and 1.7 dB on two scenes and holds on the third, but the plan no
    longer earns it: each baseline gains more, the rise from I shrinks (courtyard +1.33,
    tower_yard +3.48, monument +0.36) and on monument the plan trails both baselines — the
    evaluator, trained on renders with the fog, misreads the clean ones.
    Then with an evaluator trained on open-sky renders (57 NeRFs of the training scenes, the
    shipped model's recipe, ``flynerf evaluator dataset --open-sky``; not shipped: held-out
    accuracy 0.648, ROC AUC 0.655 on open-sky renders of the test scenes, against 0.621 /
    0.693 for the shipped model on the same renders), ``--set open_sky=true --evaluator
    MODEL``, held-out 10% PSNR I / II / random / farthest: courtyard s0 19.76 / 20.49 /
    21.52 / 20.90, tower_yard s1 14.33 / 18.64 / 18.56 / 18.62, monument s2 16.17 / 17.11 /
    17.13 / 17.08. Flight II is better than with the fog on every scene (+1.7, +1.7, +0.2 dB),
    but the plan only ties the baselines, and the rise from I reaches 2.5 dB on tower_yard
    alone (with the fog: tower_yard and monument). The map (Spearman of the evaluator's
    probability with the true PSNR at 60 candidates, against the fog-trained evaluator's with
    the open sky): courtyard 0.11 / 0.29, tower_yard 0.48 / -0.12, monument 0.54 / 0.38; on
    courtyard and tower_yard 14 and 15 of the 16 captures went to the 2 m layer, and the
    worst held-out views after flight II are then higher up. Off by default.
    Again in session 21 (the shipped evaluator, this code), held-out 10% PSNR I / II /
    random / farthest with the open sky: courtyard s0 19.62 / 21.02 / 20.02 / 20.36,
    tower_yard s1 14.83 / 18.30 / 18.54 / 18.78, monument s2 16.25 / 17.21 / 17.59 / 17.47;
    with the fog (the default) 17.67 / 18.97 / 18.04 / 17.89, 12.99 / 17.34 / 14.28 / 17.67,
    14.31 / 16.84 / 16.05 / 16.24. Every arm's map is better with it; the plan leads both
    baselines on courtyard alone, and the rise reaches 2.5 dB on tower_yard alone."""
    horizon_margin_deg: float = 3.0
    """with ``open_sky``: how far under the horizon the environment map draws too
    (:attr:`flynerf.ground.nerf.sampler.SamplerConfig.horizon_margin_deg`). Flight I of the
    three demo missions, retrained 100 s with the open sky, held-out 10% PSNR at 0 / 3
    degrees: courtyard 19.20 / 19.83, tower_yard 14.47 / 15.26, monument 13.50 / 16.30 dB"""
    far_ground_m: float = 40.0
    """with ``open_sky``: how far from the scene's centre the ground counts as far and is the
    NeRF's far-ground texture (:attr:`flynerf.ground.nerf.sampler.SamplerConfig.far_ground_m`,
    where flight I retrained on the three demo surveys is measured with and without it); inf:
    nowhere. 40 m is the report's ``far_m``, 2.5 times the demo geofence's half-width, and short
    of the simulator's ground edge (60 m, which the texture learns wherever views saw it). The
    worst 10% of the held-out views then have 7 / 4 % (courtyard s0, flight I / II), 41 / 0 %
    (monument s2) of their error on far background, against 21 / 24 % and 15 / 0 % with the
    open sky alone; tower_yard s1's stays 91 / 53 % — its sky above the horizon, which flight
    I's downward views never saw"""
    nerf_sky_profile: int = 8
    """with ``open_sky``: cells of the NeRFs' sky profile, a sky colour by elevation alone
    added to the environment map's above the horizon (:attr:`flynerf.ground.nerf.model.ModelConfig.sky_profile`;
    0: none). Every arm uses it. Tower_yard s1's worst held-out views (low, looking across the
    scene at the horizon) had 56-79 % of their squared error in the sky: flight I's downward
    views never saw it, and each arm's captures taught the environment map only the azimuths
    they looked in. The default demos' flights I retrained from their surveys and every arm
    trained again on the same images (session 31; held-out 10% PSNR I / II / random /
    farthest, none -> 8 cells): courtyard s0 19.84 / 23.56 / 21.32 / 21.88 -> 19.56 / 23.30 /
    21.56 / 21.68, tower_yard s1 15.68 / 24.43 / 21.78 / 23.92 -> 15.68 / 25.72 / 24.79 /
    26.00, monument s2 17.15 / 19.85 / 19.55 / 19.87 -> 17.15 / 19.92 / 20.00 / 19.86 (flight
    II's mean PSNR 27.21 / 28.03 / 21.65 -> 27.39 / 29.20 / 21.86 dB). Flight II is as good or
    better on all three, tower_yard's by 1.3 dB, and its baselines gain more: the plan's lead
    there over random 2.65 -> 0.93 dB, over farthest point 0.51 -> -0.28 — what the sky cost
    the arms whose captures looked elsewhere, not what their captures found. 32 cells:
    tower_yard 15.68 / 25.71 / 24.72 / 25.74, courtyard's flight I 19.15. The full default demos
    with 8 cells (held-out 10% PSNR I / II / random / farthest; rise; leads over random /
    farthest; wall): courtyard s0 19.56 / 23.37 / 21.56 / 21.68 (+3.81; +1.81 / +1.69; 443 s),
    tower_yard s1 15.68 / 25.72 / 24.79 / 26.00 (+10.04; +0.93 / -0.28; 441 s), monument s2
    17.15 / 19.92 / 20.00 / 19.86 (+2.77; -0.08 / +0.06; 454 s); another seed, tower_yard s2,
    none -> 8 cells: 16.10 / 24.19 / 23.86 / 23.89 -> 16.10 / 25.23 / 25.49 / 25.75 (leads +0.34 /
    +0.30 -> -0.26 / -0.52). (The evaluator's NeRFs had no profile.)"""
    seed: int = 0
    input_filter: bool = True
    """drop blurred / badly exposed frames before training; blurred means less sharp than both
    its own flight and the whole training set allow (:mod:`flynerf.ground.inputfilter`;
    counts in the report)"""
    # candidates, quality map and filter
    candidate_increment_m: float = 4.0
    """the candidate lattice's spacing (:class:`flynerf.ground.planner.CandidateConfig`). 3 m
    (586 candidates in five layers, 2 / 5 / 8 / 11 / 14 m, instead of 251 in four), tried on
    courtyard s0 from the same flight I, held-out 10% PSNR II / random / farthest: 18.15 /
    18.05 / 17.67 against 19.34 / 18.18 / 18.04 at 4 m (one run each; the quality map took
    2.2 times as long): the plan sent four captures to 11 m and kept most at 2 m"""
    min_alt_m: float = 2.0
    clearance_m: float = 1.5
    occupancy_cell_m: float = 0.5
    occupancy_alpha: float = 0.5
    occupancy_margin_m: float = 1.0  #: obstacles are looked for in the region of interest grown by this
    coverage_weight: float = 0.75
    """a candidate's quality is ``(1 - w) * evaluator probability + w * view coverage`` (the
    fraction of its render that two of flight I's views saw: :mod:`flynerf.ground.planner.coverage`);
    0 = the paper's map, the evaluator alone. 0.75 since session 32 (0.5 before): the default
    demos' flights I replanned (the sky profile, the box share 0.85), held-out 10% PSNR of flight
    II, lead over random / farthest, 0.5 -> 0.75: courtyard s0 23.37 +1.81/+1.69 -> 23.41
    +1.85/+1.72 (the same plan but for one capture), tower_yard s1 25.72 +0.93/-0.28 -> 26.48
    +1.54/+0.29, monument s2 19.92 -0.08/+0.06 -> 19.92 -0.10/+0.02; tower_yard s2 25.23
    -0.26/-0.52 -> 26.09 +0.47/+0.17. On tower_yard the evaluator scores the 2 m layer high
    (mean probability 0.91 on flight I's candidates there, which are its worst by the truth, 14.9
    dB) and the layer at 6 m on the volume's edge 0.00 (16.7 dB): at half and half the plan sent
    12 of its 16 captures to that ring, at 0.75 9 to the 2 m layer. The map's Spearman with the
    true PSNR at the 60 ground-truth candidates, 0.5 -> 0.75: 0.30 / 0.39 / 0.74 -> 0.33 / 0.70 /
    0.79 (the evaluator alone 0.23 / -0.08 / 0.52, coverage alone 0.33 / 0.86 / 0.78): coverage
    alone would rank as well, but the plan would no longer be the evaluator's. One run each.
    Half and half (before): on the three demo missions'
    flight-I candidates (Spearman with the true PSNR at 60 of them) the evaluator alone gave
    courtyard 0.75, tower_yard 0.10, monument 0.74; coverage alone 0.55 / 0.82 / 0.73; the
    blend 0.68 / 0.56 / 0.80. As a map the blend is the better one where the evaluator is weak;
    whether the *missions* gain is not settled: tower_yard seed 1 rose 2.75 dB with it against
    1.25 without, seed 4 2.89 against 3.80 (one run each)"""
    coverage_max_angle_deg: float | None = None
    """view coverage counts a training view only if its ray to a point is within this angle of
    the candidate's (:attr:`flynerf.ground.planner.coverage.CoverageConfig.max_angle_deg`);
    None (the default): from any direction. The survey circles the scene looking in and down
    (20-40 degrees under the horizon), so the views it never took — along the ground from 2 m,
    straight down from above the centre — are the ones the NeRF gets wrong. As a map it ranks
    the candidates far better (session 27; Spearman with the true PSNR at the default demos'
    60 ground-truth candidates, flight I; courtyard s0 / tower_yard s1 / monument s2):
    coverage from any direction 0.29 / 0.88 / 0.59, within 15 degrees 0.79 / 0.85 / 0.86,
    25: 0.76 / 0.86 / 0.76, 50: 0.51 / 0.89 / 0.59; the evaluator's probability 0.17 / 0.06 /
    -0.07, the default blend 0.23 / 0.67 / 0.15, the blend at 15 degrees 0.48 / 0.67 / 0.36.
    The missions did not gain: at 20 degrees, the default demos' flights I replanned, held-out
    10% PSNR of II 20.66 / 23.32 / 17.23 against 20.90 / 23.58 / 17.27 (the same 'worst'
    selection still sent 13 of courtyard's 16 captures to the 2 m layer, its coverage 0.01).
    Again at 20 degrees with ``coverage_weight`` 0.75 (session 32, the default demos' flights I
    replanned; held-out 10% PSNR of II, lead over random / farthest): courtyard s0 23.14
    +1.58/+1.48, tower_yard s1 25.98 +1.14/-0.02, monument s2 19.87 -0.15/-0.04, against any
    direction's in the full demos 23.41 +1.85/+1.72, 26.51 +1.57/+0.32, 19.92 -0.10/+0.01"""
    threshold: float = 0.7
    max_jump: float = 0.4
    min_region: int = 2
    # plan
    max_extra: int = 16
    pose_spacing_m: float = 6.0  #: extra poses in one region keep this apart (halved when they do not fit)
    selection: str = "hybrid"
    """how a low region's share of the budget is picked (:func:`flynerf.ground.planner.select_poses`):
    'hybrid' (the default since session 27: ``hybrid_share`` of the budget as 'worst' picks it,
    the rest by farthest point over every reachable candidate), 'worst' (lowest quality
    first, ``pose_spacing_m`` apart; the default before), 'spread' (quality-weighted
    farthest point from the survey's cameras), 'cover' (no per-region shares: greedy
    coverage of every low candidate's deficit ``1 - quality`` with a kernel of radius
    ``pose_spacing_m``) or 'blend' (no shares: weighted farthest point over every candidate,
    the low regions weighted up; ``blend_floor``). Demos, default preset, held-out 10% PSNR of
    flight II worst / spread: courtyard s0 20.18 / 20.16, monument s2 16.48 / 16.62,
    tower_yard s1 16.95 / 16.44 — no winner, so 'worst' stays. With 32 extra images both
    trail the baselines on monument (16.16 / 16.50 against random 17.63 / 17.92): 'worst'
    put all 32 at 2 m, 'spread' 26. 'cover', the same flights I replanned (held-out 10% PSNR
    of II, lead over random / farthest), worst against cover: courtyard s0 18.79 +0.11/+1.12
    against 18.74 +0.15/+1.03, tower_yard s1 16.96 +3.06/+0.67 against 16.39 +2.16/-0.32,
    monument s2 16.93 +1.10/+0.70 against 16.61 +0.64/+0.16 — 'worst' stays. Tried and not
    kept (session 21): a greedy next-best-view over the candidates' rendered surface points,
    each owed views until three cameras saw it and weighted by its candidate's deficit; the
    same flights I replanned, held-out 10% PSNR of II worst / surface: courtyard s0 18.97 /
    18.60, tower_yard s1 17.34 / 15.84, monument s2 16.84 / 16.75; with ``open_sky``
    courtyard 21.02 / 19.66, tower_yard 18.30 / 18.59. It sent 12-14 of the 16 to the 2 m
    layer, most of them 4-12 m from the centre; farthest-point put 14 there on tower_yard,
    half of them at the volume's edge, and won by 1.9 dB. Tried and not kept (session 24):
    each region's share split across the lattice's altitude layers in proportion to the
    layer's deficit ``sum(1 - quality)`` ('worst' inside each layer), the default demos'
    flights I replanned (held-out 10% PSNR of II against 'worst' in the full demo, 20.90 /
    23.58 / 17.27): courtyard s0 21.33 (lead over random / farthest +1.04 / +0.55),
    tower_yard s1 23.54, monument s2 16.75 — captures by layer 9/5/2/0, 5/8/2/1, 7/6/2/1 of
    16 instead of 14/1/0/1, 1/12/1/2, 10/5/0/1; with the far-ground-trained evaluator
    (session 23) 20.90 / 22.26 / 16.12.
    Why 'hybrid' (session 27): the held-out views that stay worst after a 'worst' plan lie
    outside the region it filled. On the default demos 'worst' sent 14 of courtyard's 16
    captures and 10 of monument's to the 2 m layer, which holds 12-14 % of the held-out views;
    flight II's worst 16 held-out views then looked down on the centre from above (courtyard:
    15 at 5-10 m, all within 7 m of the centre; monument: all at 7-14 m, within 10 m), where
    random and farthest-point, spread over the volume, had put some of theirs. The default
    demos' flights I replanned (held-out 10% PSNR of II, lead over random / farthest): 'worst' 20.90 +0.62/+0.12, 23.58 +3.04/+0.22, 17.27 -0.33/+0.19
    (courtyard s0, tower_yard s1, monument s2); 'hybrid' at ``hybrid_share`` 0.75 22.23
    +1.91/+0.89, 23.88 +3.22/+0.50, 17.48 -0.11/+0.41 (the full demos from scratch: 22.23,
    23.84, 17.47); at 0.5 21.83 +1.51/+0.49, 24.01
    +3.47/+0.63, 17.00 -0.60/-0.08; 'worst' with ``pose_spacing_m`` 10 21.13 / 23.24 / 17.25.
    Three more seeds, full demos with 'worst' then replanned with 'hybrid' 0.75: courtyard s1
    20.70 +0.88/+0.37 against 21.52 +1.69/+1.18, tower_yard s2 23.40 +3.04/+0.24 against
    23.23 +2.87/+0.07, monument s0 17.06 -0.27/-0.03 against 17.04 -0.36/-0.05.
    (The held-out poses keep away from every arm's captures, so a baseline's figure moves with
    the plan too: courtyard's farthest-point arm, trained the same, read 20.78 and 21.34.)
    Session 28, with the candidates on the flight volume's +x and +y faces that the occupancy
    map had wrongly rejected (:meth:`flynerf.ground.planner.OccupancyMap.cells`; 314 / 317 /
    319 candidates instead of 243 / 248 / 251), the same flights I replanned: 23.07
    +2.76/+1.36, 24.06 +2.45/+0.50, 17.43 -0.22/-0.13 (every arm picks from the larger set;
    farthest-point put 4 / 6 / 9 of its 16 on those faces); the full demos from scratch 23.33
    +3.01/+1.62, 24.05 +2.44/+0.49, 17.43 -0.22/-0.13 (flight II's images come from the
    flown plan, so a replan's flight II can read otherwise: courtyard 23.07 replanned)."""
    blend_floor: float = 0.5
    """``selection='blend'``: the weight of a candidate outside the low regions in the weighted
    farthest point over every candidate (a low one weighs ``floor + (1 - floor)(1 - quality)``);
    1 = the farthest-point baseline itself. Measured at 0.5, replanning the three default demos
    from the same flight I (held-out 10% PSNR of II, worst against blend; 'worst' replanned
    the same way as a control gave 19.64 / 17.19 / 16.78): courtyard s0 19.68 against 19.32,
    tower_yard s1 16.90 against 16.59, monument s2 16.82 against 16.50 — worse on all three,
    so 'worst' stays"""
    hybrid_share: float = 0.75
    """``selection='hybrid'``: the share of the budget picked as 'worst' does (rounded: 12 of
    16); the rest goes by farthest point over every reachable candidate, from the survey's
    cameras and the poses already chosen (1 = 'worst' alone, 0 = the farthest-point
    baseline). 0.75 against 0.5: see ``selection``. Again with the lattice's faces back
    (session 28; the default full demos' flights I replanned, held-out 10% PSNR of II, lead over
    random / farthest; courtyard s0, tower_yard s1, monument s2): 0.5 22.70 +2.39/+0.99, 23.99
    +2.39/+0.43, 17.56 -0.09/+0.01; 0.625 22.69 +2.37/+0.98, 24.10 +2.49/+0.54, 17.55
    -0.10/0.00; 0.75 in the full demos 23.33 +3.01/+1.62, 24.05 +2.44/+0.49, 17.43
    -0.22/-0.13 — within the replans' noise on two scenes, behind on courtyard: 0.75 stays"""
    speed_mps: float = 5.0
    order: str = "2opt"
    battery_s: float = 900.0
    # evaluation (simulation only)
    eval_poses: int = 160
    """held-out poses (simulation only). The figures are quantiles of their PSNR: with 40 the
    10% quantile rests on 4 views. The same demos re-evaluated with 160 (the first 40 are the
    same poses) moved by up to 1.0 dB (courtyard s0 lead over random +1.11 -> +0.11, monument
    s2 +0.45 -> +1.10); rendering the 120 more costs about 40 s."""
    eval_min_distance_m: float = 2.0  #: held-out poses keep this far from every captured pose
    far_m: float = 40.0
    """simulation only: a held-out view's pixels whose true depth is at least this (or the sky)
    are its far background; the report says what share of the worst views' squared error lies
    there (:func:`flynerf.ground.mission.report.worst_far_error`). 40 m is well outside every
    test scene's flight volume, so a large share is error no capture inside it can do much
    about. On the default demos (share of the worst 16 of 160 views' error, flight I / II /
    random / farthest): courtyard s0 72 / 73 / 46 / 65 %, tower_yard s1 95 / 91 / 93 / 86 %,
    monument s2 75 / 5 / 69 / 71 %; with ``open_sky`` courtyard 21 / 24 / 12 / 12 %, tower_yard
    94 / 89 / 87 / 92 %, monument 15 / 0 / 20 / 14 %. Where it is high the arms differ in how
    much of the horizon their low captures showed the NeRF, not in what the plan found wrong
    with the scene"""
    candidate_eval_max: int = 60  #: candidate poses also scored against ground truth
    baselines: bool = True
    oracle_baseline: bool = False
    """simulation only: one more arm, the same filter and pose selection fed the *true* quality
    of every candidate (its flight-I render against the ground truth:
    :func:`flynerf.ground.mission.simtruth.truth_quality`) instead of the evaluator's map, and
    trained like the baselines. It says how much of the plan's gain, or of its shortfall, lies
    in the map and how much in what the planner does with it; the report gives the map's
    rank correlation with the truth beside it. Measured by hand before it was an arm (default
    preset, the same flight I; held-out 10% PSNR of II, rise from I, lead over random /
    farthest-point), evaluator map against true map: courtyard s0 18.79 +0.99 +0.11/+1.12
    against 19.68 +1.79 +1.05/+1.90; tower_yard s1 16.96 +3.96 +3.06/+0.67 against 16.62
    +3.61 +2.27/+0.29; monument s2 16.93 +2.71 +1.10/+0.70 against 16.81 +2.62 +0.96/+0.63.
    Only courtyard's plan is held back by the map; on the other two a perfect map plans no
    better, and farthest-point coverage stays within a dB of either. Again in session 24 (the
    open sky and far ground, the threshold matched: ``oracle_at_db``), the default demos'
    flights I replanned, held-out 10% PSNR II / random / farthest / oracle (the map's
    Spearman with the truth): courtyard s0 20.88 / 20.32 / 20.78 / 22.67 (0.27), tower_yard
    s1 24.06 / 21.23 / 23.38 / 22.82 (0.61), monument s2 17.25 / 17.59 / 17.07 / 17.76 (0.26).
    The map holds courtyard's plan back (the truth sent 11 of 16 captures to 10-14 m near the
    centre, the evaluator's map 14 to 2 m); on the other two a true map leads farthest-point
    by -0.57 and +0.69 dB. With the 'hybrid' selection (session 28, the default demos'
    flights I replanned; held-out 10% PSNR of II / oracle, the map's Spearman with the truth):
    courtyard s0 22.53 / 22.82 (0.27), tower_yard s1 23.90 / 23.09 (0.61), monument s2 17.48 /
    17.21 (0.26) — a true map plans no better than the evaluator's. Off by default: it costs
    a training run (``train_s_II``) and a ground-truth render of every candidate."""
    oracle_at_db: float | None = None
    """the oracle arm's threshold in true PSNR: its quality map equals ``threshold`` there
    (:func:`flynerf.ground.mission.simtruth.truth_quality`). None (the default): the PSNR that
    puts as many candidates under the threshold as the evaluator's map did
    (:func:`~flynerf.ground.mission.simtruth.matched_at_db`), so the oracle ranks by the truth
    and spends the plan's budget; 20 is the evaluator's label rule. With the open sky most
    flight-I renders are above 20 dB: at 20 the oracle's filter kept 2 low candidates on
    courtyard s0 and its arm took 2 extra images where the plan took 16 (session 24)"""
    # waiting on the drone
    flight_timeout_s: float = 900.0

    def __post_init__(self):
        for name in ("steps_I", "steps_II"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
                raise ValueError(f"{name} must be a whole number of steps >= 1, or None to train by time alone, got {v!r}")
        if isinstance(self.nerf_res, bool) or not isinstance(self.nerf_res, int) or not 16 <= self.nerf_res <= 512:
            raise ValueError(f"nerf_res must be a whole number of grid vertices per axis in [16, 512], got {self.nerf_res!r}")
        if isinstance(self.nerf_sky_profile, bool) or not isinstance(self.nerf_sky_profile, int) or \
                self.nerf_sky_profile < 0 or self.nerf_sky_profile == 1:
            raise ValueError(f"nerf_sky_profile must be 0 (none) or a whole number of cells >= 2, got {self.nerf_sky_profile!r}")
        if not 0.0 < self.nerf_inner_share < 1.0:
            raise ValueError(f"nerf_inner_share must lie strictly between 0 and 1 (a share of the grid), "
                             f"got {self.nerf_inner_share!r}")
        for name in ("train_s_I", "train_s_II"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be a positive number of seconds, got {getattr(self, name)!r}")
        if not 0.0 <= self.horizon_margin_deg < 90.0:
            raise ValueError(f"horizon_margin_deg must lie in [0, 90) degrees, got {self.horizon_margin_deg}")
        if not self.far_ground_m > 0:
            raise ValueError(f"far_ground_m must be > 0 metres (inf: off), got {self.far_ground_m}")
        if not 0.0 <= self.coverage_weight <= 1.0:
            raise ValueError(f"coverage_weight must lie in [0, 1] (0 = the evaluator alone), got {self.coverage_weight}")
        from flynerf.ground.planner.route import WITHIN

        if self.selection not in WITHIN:
            raise ValueError(f"selection must be one of {', '.join(map(repr, WITHIN))}, got {self.selection!r}")
        if not self.far_m > 0:
            raise ValueError(f"far_m must be a positive distance in metres, got {self.far_m!r}")
        if self.oracle_at_db is not None and not math.isfinite(self.oracle_at_db):
            raise ValueError(f"oracle_at_db must be a finite PSNR in dB, or None to match the map's low share, "
                             f"got {self.oracle_at_db}")
        if self.coverage_max_angle_deg is not None and not 0.0 < self.coverage_max_angle_deg <= 180.0:
            raise ValueError(f"coverage_max_angle_deg must lie in (0, 180] degrees, or None for any direction, "
                             f"got {self.coverage_max_angle_deg}")
        if not 0.0 <= self.hybrid_share <= 1.0:
            raise ValueError(f"hybrid_share must lie in [0, 1] (1 = 'worst' alone), got {self.hybrid_share}")
        if not 0.0 <= self.blend_floor <= 1.0:
            raise ValueError(f"blend_floor must lie in [0, 1] (1 = farthest-point coverage), got {self.blend_floor}")
        if not 0.0 < self.threshold < 1.0:
            raise ValueError(f"threshold is a probability in (0, 1), got {self.threshold}")


PRESETS = {
    "quick": dict(steps_I=400, train_s_I=60.0, steps_II=150, train_s_II=40.0, candidate_increment_m=5.0, max_extra=10, eval_poses=60,
                  candidate_eval_max=30),
    "default": {},
    "full": dict(steps_I=2400, train_s_I=360.0, steps_II=900, train_s_II=220.0, candidate_increment_m=3.0, max_extra=24, eval_poses=240,
                 candidate_eval_max=120),
}


def preset(name: str, **overrides) -> MissionConfig:
    if name not in PRESETS:
        raise ValueError(f"unknown quality preset {name!r}: choose from {', '.join(PRESETS)}")
    return dataclasses.replace(MissionConfig(), **{**PRESETS[name], **overrides})


def place(truth=None, geofence=None, roi=None, look_at=None) -> dict:
    """MissionConfig fields for where a mission flies: a simulated scene's volume, bounds and
    look-at (``truth``, a SimTruth) first, then any given geofence / roi (6 numbers: the low
    corner, then the high one) and look-at, which win."""
    kw = {}
    if truth is not None:
        lo, hi = truth.scene.flight_volume_array()
        blo, bhi = truth.scene.bounds_array()
        kw.update(geofence_lo=tuple(lo), geofence_hi=tuple(hi), roi_lo=tuple(blo), roi_hi=tuple(bhi),
                  look_at=tuple(truth.scene.look_at))
    if geofence:
        kw.update(geofence_lo=tuple(geofence[:3]), geofence_hi=tuple(geofence[3:]))
    if roi:
        kw.update(roi_lo=tuple(roi[:3]), roi_hi=tuple(roi[3:]))
    if look_at:
        kw.update(look_at=tuple(look_at))
    return kw
