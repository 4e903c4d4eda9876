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
    assert parse_sets(["oracle_baseline=true", "open_sky=off"], *both) == [{"open_sky": False}, {"oracle_baseline": True}]
    with pytest.raises(ValueError, match="oracle_at_db must be a finite PSNR"):
        ExperimentConfig(oracle_at_db=float("inf"))
    with pytest.raises(SettingsError, match="--set roi_lo is not a setting --set can give"):
        parse_sets(["roi_lo=1"], MissionConfig)
    with pytest.raises(SettingsError, match="FIELD one of .*got 'nonsense=1'"):
        parse_sets(["nonsense=1"], *both)
    with pytest.raises(SettingsError, match="--set oracle_baseline: cannot read 'maybe' as bool"):
        parse_sets(["oracle_baseline=maybe"], *both)


def test_mission_and_trainer_refuse_a_horizon_margin_outside_0_90():
    from flynerf.ground.mission.config import MissionConfig
    from flynerf.ground.nerf.trainer import TrainConfig, with_open_sky

    with pytest.raises(ValueError, match=r"horizon_margin_deg must lie in \[0, 90\)"):
        MissionConfig(horizon_margin_deg=-1.0)
    with pytest.raises(ValueError, match=r"horizon_margin_deg must lie in \[0, 90\)"):
        with_open_sky(TrainConfig(), True, 95.0)
    cfg = with_open_sky(TrainConfig(), True, 3.0)
    assert cfg.model.sampler.open_sky and cfg.model.sampler.horizon_margin_deg == 3.0
    assert np.isclose(cfg.model.sampler.sky()[1], -np.sin(np.radians(3.0)))
    assert with_open_sky(TrainConfig(), False, 3.0).model.sampler.sky()[1] == np.inf  # no open sky, no margin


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


def test_the_grid_resolution_scales_the_whole_schedule_and_refuses_nonsense():
    from flynerf.ground.mission.config import MissionConfig
    from flynerf.ground.nerf.field import FieldConfig
    from flynerf.ground.nerf.trainer import TrainConfig, with_grid_res

    assert with_grid_res(TrainConfig(), 160).model.field.res_schedule == FieldConfig().res_schedule == (48, 96, 160)
    assert with_grid_res(TrainConfig(), 224).model.field.res_schedule == (67, 134, 224)
    assert parse_sets(["nerf_res=224"], MissionConfig) == [{"nerf_res": 224}]
    for bad in (8, 1000, 160.5, True):
        with pytest.raises(ValueError, match="nerf_res must be a whole number of grid vertices per axis"):
            MissionConfig(nerf_res=bad)
    with pytest.raises(ValueError, match="grid resolution must lie in"):
        with_grid_res(TrainConfig(), 4)


def test_the_boxs_share_of_the_grid_is_a_mission_setting_and_refuses_nonsense():
    """``nerf_inner_share``, ``nerf_res`` and the sky profile reach the recipe every arm trains
    with (:func:`train_config`), and are refused where they make no sense."""
    from flynerf.ground.mission.config import MissionConfig
    from flynerf.ground.mission.nerf import train_config

    assert parse_sets(["nerf_inner_share=0.75"], MissionConfig) == [{"nerf_inner_share": 0.75}]
    for bad in (0.0, 1.0, -0.5, 1.5):
        with pytest.raises(ValueError, match="nerf_inner_share must lie strictly between 0 and 1"):
            MissionConfig(nerf_inner_share=bad)
    tc = train_config(MissionConfig(nerf_inner_share=0.7, nerf_res=96, seed=3), open_sky=True)
    assert tc.inner_share == 0.7 and tc.model.field.res_schedule[-1] == 96 and tc.seed == 3
    assert tc.model.sampler.open_sky and tc.model.sampler.far_ground_m == 40.0
    # the sky profile: with the open sky, and not without it
    for kw, sky, want in (({"nerf_sky_profile": 12}, True, 12), ({"nerf_sky_profile": 0}, True, 0),
                          ({"nerf_sky_profile": 12}, False, 0)):
        assert train_config(MissionConfig(**kw), sky).model.sky_profile == want, kw
    for bad in (1, -2, 8.0, True):
        with pytest.raises(ValueError, match="nerf_sky_profile must be 0"):
            MissionConfig(nerf_sky_profile=bad)


def test_the_mission_notes_where_the_evaluators_renders_differ_from_its_own():
    """The evaluator's card names the sky, far ground and box share of the NeRFs it learned
    from; the mission says which of them its own NeRFs do not share, and nothing when all match."""
    from flynerf.ground.mission.config import MissionConfig
    from flynerf.ground.mission.nerf import evaluator_notes

    cfg = MissionConfig()  # open sky, far ground 40 m, share 0.85
    assert evaluator_notes(cfg, True, True, 3.0, 40.0, 0.85) == []
    assert evaluator_notes(cfg, True, True, 3.0, 40.0, None) == []  # a mixed card: nothing to compare
    (line,) = evaluator_notes(cfg, True, True, 3.0, 40.0, 0.5)
    assert "took 0.5 of the grid" in line and "takes 0.85" in line and "--set nerf_inner_share=0.5" in line
    (line,) = evaluator_notes(cfg, True, True, 3.0, None, 0.85)
    assert "far ground off" in line and "at 40 m" in line
    sky, share = evaluator_notes(cfg, True, True, None, None, 0.5)  # the shipped card: fog, the engine's share
    assert "without the open sky" in sky and "--set open_sky=false" in sky and "took 0.5 of the grid" in share
    assert evaluator_notes(MissionConfig(nerf_inner_share=0.5), False, True, None, None, 0.5) == []
    # the sky profile (cfg's 8 cells): an open-sky evaluator whose NeRFs had none is told apart
    (line,) = evaluator_notes(cfg, True, True, 3.0, 40.0, 0.85, 0)
    assert "with no sky profile" in line and "have a sky profile of 8 cells" in line and "--set nerf_sky_profile=0" in line
    assert evaluator_notes(cfg, True, True, 3.0, 40.0, 0.85, 8) == []
    assert evaluator_notes(MissionConfig(nerf_sky_profile=0), True, True, 3.0, 40.0, 0.85, 0) == []
    assert len(evaluator_notes(cfg, True, True, None, None, 0.85, 0)) == 1  # a fog card: the open sky's note alone
