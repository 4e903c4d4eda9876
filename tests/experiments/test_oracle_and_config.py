import numpy as np
import pytest

from flynerf.experiments.arms import matched_at_db, truth_quality
from flynerf.ground.settings import SettingsError, parse_sets


def test_truth_quality_meets_the_threshold_at_the_label_rules_psnr_and_rises_with_it():
    q = truth_quality([10.0, 18.0, 20.0, 22.0, 35.0, np.inf], threshold=0.7, at_db=20.0)
    assert q[2] == pytest.approx(0.7)
    assert np.all(np.diff(q) > 0) and 0.0 < q[0] < 0.02 and q[-1] == pytest.approx(1.0)
    # the filter's threshold splits the candidates where the PSNR bound does
    assert list(q < 0.7) == [True, True, False, False, False, False]
    assert truth_quality([16.0], threshold=0.5, at_db=16.0)[0] == pytest.approx(0.5)


def test_truth_quality_refuses_bad_input():
    with pytest.raises(ValueError, match="NaN"):
        truth_quality([20.0, np.nan])
    with pytest.raises(ValueError, match="scale_db"):
        truth_quality([20.0], scale_db=0.0)
    with pytest.raises(ValueError, match="threshold"):
        truth_quality([20.0], threshold=1.0)


def test_matched_at_db_puts_as_many_renders_low_as_the_map_has():
    psnr = np.array([24.0, 18.0, 30.0, 21.0, np.inf, 19.0])
    for n in range(len(psnr) + 1):
        at = matched_at_db(psnr, n)
        assert int((truth_quality(psnr, 0.7, at_db=at) < 0.7).sum()) == n
    assert matched_at_db(psnr, 2) == pytest.approx(20.0)  # half-way between 19 and 21
    assert matched_at_db(psnr, 0) == pytest.approx(17.0)
    with pytest.raises(ValueError, match=r"n_low must be a whole number in \[0, 6\], got 7"):
        matched_at_db(psnr, 7)
    with pytest.raises(ValueError, match="NaN"):
        matched_at_db([20.0, np.nan], 1)
    with pytest.raises(ValueError, match="no PSNR"):
        matched_at_db([], 0)


def test_oracle_threshold_is_matched_by_default_or_a_finite_psnr_given_by_set():
    from flynerf.experiments.simmission import ExperimentConfig
    from flynerf.ground.mission.config import MissionConfig

    assert ExperimentConfig().oracle_at_db is None
    both = (MissionConfig, ExperimentConfig)
    assert parse_sets(["oracle_at_db=20"], *both) == [{}, {"oracle_at_db": 20.0}]
    assert parse_sets(["oracle_at_db=none", "max_extra=4"], *both) == [{"max_extra": 4}, {"oracle_at_db": None}]
    assert parse_sets(["oracle_baseline=true", "nerf.model.sampler.open_sky=off"], *both) == [
        {"nerf": {"model": {"sampler": {"open_sky": False}}}}, {"oracle_baseline": True}]
    with pytest.raises(ValueError, match="oracle_at_db must be a finite PSNR"):
        ExperimentConfig(oracle_at_db=float("inf"))
    with pytest.raises(SettingsError, match="--set roi_lo takes 3 comma-separated numbers, got '1'"):
        parse_sets(["roi_lo=1"], MissionConfig)
    assert parse_sets(["roi_lo=-1,-2,0"], MissionConfig) == [{"roi_lo": (-1.0, -2.0, 0.0)}]
    with pytest.raises(SettingsError, match="--set nonsense: no such setting; the settings are drone_id, .*nerf.*"):
        parse_sets(["nonsense=1"], *both)
    with pytest.raises(SettingsError, match="--set open_sky: no such setting; did you mean nerf.model.sampler.open_sky"):
        parse_sets(["open_sky=off"], *both)
    with pytest.raises(SettingsError, match="--set oracle_baseline: cannot read 'maybe' as bool"):
        parse_sets(["oracle_baseline=maybe"], *both)


def test_a_horizon_margin_outside_0_90_is_refused_where_the_field_is_defined():
    from flynerf.ground.mission.config import preset
    from flynerf.ground.nerf.sampler import SamplerConfig
    from flynerf.ground.nerf.config import TrainConfig
    from flynerf.ground.settings import replaced

    with pytest.raises(ValueError, match=r"nerf.model.sampler.horizon_margin_deg must lie in \[0, 90\)"):
        preset("default", nerf={"model": {"sampler": {"horizon_margin_deg": -1.0}}})
    with pytest.raises(ValueError, match=r"horizon_margin_deg must lie in \[0, 90\)"):
        SamplerConfig(open_sky=True, horizon_margin_deg=95.0)
    cfg = replaced(TrainConfig(), {"model": {"sampler": {"open_sky": True, "horizon_margin_deg": 3.0}}})
    assert cfg.model.sampler.open_sky and cfg.model.sampler.horizon_margin_deg == 3.0
    assert np.isclose(cfg.model.sampler.sky()[1], -np.sin(np.radians(3.0)))
    off = replaced(cfg, {"model": {"sampler": {"open_sky": False}}})
    assert off.model.sampler.sky()[1] == np.inf  # no open sky, no margin


def test_demo_refuses_a_missing_evaluator_before_starting_anything(tmp_path):
    from flynerf.demo import main

    with pytest.raises(SystemExit, match="--evaluator .*no such file"):
        main(["--scene", "courtyard", "--out", str(tmp_path / "d"), "--evaluator", str(tmp_path / "none.onnx")])
    assert not (tmp_path / "d").exists()


def test_mission_refuses_an_unknown_selection_or_order():
    from flynerf.ground.mission.config import MissionConfig

    with pytest.raises(ValueError, match="selection must be one of 'worst', 'hybrid', got 'blend'"):
        MissionConfig(selection="blend")
    with pytest.raises(ValueError, match="order must be '2opt' or 'subsequent'"):
        MissionConfig(order="random")


def test_mission_training_budgets_are_whole_steps_or_none_and_positive_seconds():
    from flynerf.ground.mission.config import MissionConfig, preset

    for bad in (0, -5, 1.5, True, "100"):
        with pytest.raises(ValueError, match="steps_I must be a whole number of steps >= 1, or None"):
            MissionConfig(steps_I=bad)
    with pytest.raises(ValueError, match="train_s_II must be a positive number of seconds"):
        MissionConfig(train_s_II=0.0)
    assert MissionConfig(steps_I=None, steps_II=None).steps_I is None  # by time alone
    assert parse_sets(["steps_I=none", "steps_II=200"], MissionConfig) == [{"steps_I": None, "steps_II": 200}]
    with pytest.raises(SettingsError, match="--set steps_II: cannot read '2.5'"):
        parse_sets(["steps_II=2.5"], MissionConfig)
    # every preset budgets in steps, with a time limit over them
    for name in ("quick", "default", "full"):
        c = preset(name)
        assert c.steps_I > c.steps_II > 0 and c.train_s_I > c.train_s_II > 0


def test_the_mission_holds_its_nerf_recipe_as_a_train_config_set_by_dotted_paths():
    """``MissionConfig.nerf`` is the recipe every arm trains with (:func:`train_config`: the
    mission's seed, the open sky and sky profile only with a region of interest); a dotted
    ``--set`` reaches any field of it, and each rule is checked where its field is defined."""
    from flynerf.ground.mission.config import MISSION_NERF, MissionConfig, preset
    from flynerf.ground.mission.nerf import train_config
    from flynerf.ground.nerf.config import TrainConfig

    assert MissionConfig().nerf == MISSION_NERF and MISSION_NERF.inner_share == 0.85
    assert MISSION_NERF.model.sky_profile == 8 and MISSION_NERF.model.sampler.far_ground_m == 40.0
    assert MISSION_NERF.model.field == TrainConfig().model.field  # the engine's grid: 48 / 96 / 160
    (sets,) = parse_sets(["nerf.inner_share=0.7", "nerf.model.field.res_schedule=32,64,96", "seed=3"], MissionConfig)
    assert sets == {"nerf": {"inner_share": 0.7, "model": {"field": {"res_schedule": (32, 64, 96)}}}, "seed": 3}
    cfg = preset("quick", **sets)
    assert cfg.steps_I == 400 and cfg.nerf.model.sky_profile == 8  # the preset and the rest of the recipe stay
    tc = train_config(cfg, open_sky=True)
    assert tc.inner_share == 0.7 and tc.model.field.res_schedule == (32, 64, 96) and tc.seed == 3
    assert tc.model.sampler.open_sky and tc.model.sampler.far_ground_m == 40.0 and tc.model.sky_profile == 8
    no_roi = train_config(cfg, open_sky=False)
    assert no_roi.model.sampler.open_sky is False and no_roi.model.sky_profile == 0
    for path, bad, msg in (("nerf.inner_share", 1.0, "nerf.inner_share must lie strictly between 0 and 1"),
                           ("nerf.model.sky_profile", 1, "nerf.model.sky_profile must be 0 .none. or a whole number"),
                           ("nerf.model.field.res_schedule", (96, 48), "nerf.model.field.res_schedule must be whole numbers")):
        (sets,) = parse_sets([f"{path}={','.join(map(str, bad)) if isinstance(bad, tuple) else bad}"], MissionConfig)
        with pytest.raises(ValueError, match=msg):
            preset("default", **sets)
    with pytest.raises(ValueError, match="nerf.seed: the mission's NeRFs take the mission's seed"):
        preset("default", nerf={"seed": 4})


def test_the_mission_notes_where_the_evaluators_recipe_differs_from_its_own():
    """The evaluator's card holds the recipe of the NeRFs it learned from; the mission's notes
    are the diff of the two configs, each with the --set that would render what it learned."""
    from flynerf.ground.evaluator import Scorer, default_model_path
    from flynerf.ground.evaluator.onnx_io import model_path
    from flynerf.ground.mission.config import MissionConfig
    from flynerf.ground.mission.nerf import evaluator_notes, recipe, train_config
    from flynerf.ground.settings import replaced

    mine = recipe(train_config(MissionConfig(), True))
    assert evaluator_notes(mine, dict(mine), True) == []
    assert evaluator_notes(mine, None, True) == []  # a mixed card or none: nothing to compare
    theirs = {**mine, "inner_share": 0.5}
    (line,) = evaluator_notes(mine, theirs, True)
    assert "nerf.inner_share=0.5" in line and "have 0.85" in line and "--set nerf.inner_share=0.5 renders" in line
    (line,) = evaluator_notes(mine, {**mine, "model.sky_profile": 0}, True)
    assert "--set nerf.model.sky_profile=0" in line
    # the shipped evidence model learned from the mission's own recipe: nothing to note
    assert evaluator_notes(mine, Scorer(default_model_path()).recipe, True) == []
    # the paper's CNN's card: the engine's recipe (fog, share 0.5); what the open sky holds is not compared
    shipped = Scorer(model_path("paper")).recipe
    sky, share = evaluator_notes(mine, shipped, True)
    assert "nerf.model.sampler.open_sky=False" in sky and "have True" in sky and "nerf.inner_share=0.5" in share
    fog = recipe(train_config(replaced(MissionConfig(), {"nerf": {"inner_share": 0.5}}), False))
    assert evaluator_notes(fog, shipped, False) == []  # no region of interest: fog as the evaluator's NeRFs had
    (line,) = evaluator_notes(fog, {**fog, "model.sampler.open_sky": True}, False)
    assert "--set nerf.model.sampler.open_sky=True, with a region of interest" in line
    # the anti-aliasing's contrast is compared only where both anti-alias (a mission's scenes do not)
    assert evaluator_notes(mine, {**mine, "model.antialias_contrast": 0.2}, True) == []
    aa = {**mine, "model.antialias": True}
    (line,) = evaluator_notes(aa, {**aa, "model.antialias_contrast": 0.2}, True)
    assert "--set nerf.model.antialias_contrast=0.2" in line
    # and the cameras' refinement's settings only where both refine (a card from before them lacks them)
    assert evaluator_notes(mine, {k: v for k, v in mine.items() if k != "pose_refine_from"}, True) == []
    ref = {**mine, "model.pose_refine": True}
    (line,) = evaluator_notes(ref, {**ref, "pose_refine_from": 0.5}, True)
    assert "--set nerf.pose_refine_from=0.5" in line
