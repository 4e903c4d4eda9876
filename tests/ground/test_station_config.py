"""The station config is checked at start-up and every mistake is named."""

import json5
import pytest

from flynerf.shared.signing import new_keypair
from flynerf.ground.station import ConfigError, load_config, _mission_config

from ..conftest import REPO


def write(tmp_path, body):
    p = tmp_path / "station.json5"
    p.write_text(json5.dumps(body))
    return p


GOOD = {"station_id": "g", "out": "st", "drones": [{"id": "d1", "geofence": [-5, -5, 1, 5, 5, 9]}]}


def test_shipped_example_loads_once_its_key_exists(tmp_path):
    text = (REPO / "deploy" / "ground" / "station.json5").read_text()
    new_keypair(tmp_path / "plan.key", tmp_path / "plan.pub")
    p = tmp_path / "station.json5"
    p.write_text(text.replace('"/etc/flynerf/plan.key"', '"plan.key"'))
    cfg = load_config(p)
    assert [d.id for d in cfg.drones] == ["drone1", "drone2"] and cfg.plan_key == tmp_path / "plan.key"
    m = _mission_config(cfg, cfg.drones[0])
    assert m.drone_id == "drone1" and m.station_id == "ground1" and m.max_extra == 16 and m.geofence_hi == (16, 16, 14)
    with pytest.raises(ConfigError, match="plan_key .* does not exist"):
        load_config(write(tmp_path, {**GOOD, "plan_key": "missing.key"}))
    (tmp_path / "old.key").write_text("0" * 64)  # a shared secret of the HMAC days: not a station's private key
    with pytest.raises(ConfigError, match="old.key: not a readable PEM private key"):
        load_config(write(tmp_path, {**GOOD, "plan_key": "old.key"}))


def test_relative_paths_are_from_the_config_folder(tmp_path):
    cfg = load_config(write(tmp_path, GOOD))
    assert cfg.out == tmp_path / "st" and cfg.log_dir == tmp_path / "st" / "logs"


@pytest.mark.parametrize("body,match", [
    ({"out": "x", "drones": [{"id": "a"}]}, "'station_id' is required"),
    ({**GOOD, "drones": []}, "non-empty list"),
    ({**GOOD, "drones": [{"id": "a"}, {"id": "a"}]}, "unique"),
    ({**GOOD, "drones": [{"id": "a/b"}]}, r"drones\[0\]\.id"),
    ({**GOOD, "drones": [{"id": "a", "geofence": [0, 0, 0, 1, 1]}]}, "list of 6 numbers"),
    ({**GOOD, "drones": [{"id": "a", "geofence": [5, 0, 0, 1, 1, 1]}]}, "low corner"),
    ({**GOOD, "drones": [{"id": "a", "quality": "best"}]}, "quality must be one of"),
    ({**GOOD, "drones": [{"id": "a", "set": {"nope": 1}}]}, r"set\.nope: not a mission setting"),
    ({**GOOD, "drones": [{"id": "a", "set": {"max_extra": "many"}}]}, r"set\.max_extra must be int"),
    ({**GOOD, "drones": [{"id": "a", "set": {"steps_I": 0}}]}, r"set: steps_I must be a whole number of steps >= 1"),
    ({**GOOD, "drones": [{"id": "a", "set": {"steps_I": 500.0}}]}, r"set\.steps_I must be int"),
    ({**GOOD, "drones": [{"id": "a", "set": {"coverage_weight": 2.0}}]}, r"set: coverage_weight must lie in \[0, 1\]"),
    ({**GOOD, "drones": [{"id": "a", "set": {"nerf": {"model": {"sky_profile": 1}}}}]},
     r"set: nerf.model.sky_profile must be 0 \(none\) or a whole number of cells >= 2"),
    ({**GOOD, "drones": [{"id": "a", "set": {"nerf": {"inner_shar": 0.5}}}]}, r"set\.nerf\.inner_shar: not a mission setting"),
    ({**GOOD, "drones": [{"id": "a", "set": {"nerf": 8}}]}, r"set\.nerf must be an object of TrainConfig settings"),
    ({**GOOD, "drones": [{"id": "a", "set": {"nerf": {"model": {"field": {"res_schedule": [48, "x"]}}}}}]},
     r"set\.nerf\.model\.field\.res_schedule\[1\] must be int"),
    ({**GOOD, "drones": [{"id": "a", "colour": "red"}]}, r"unknown key\(s\) colour"),
    ({**GOOD, "zenoh": {"port": 1}}, "zenoh takes only"),
    ({**GOOD, "parallel_jobs": 0}, "parallel_jobs"),
])
def test_mistakes_are_named(tmp_path, body, match):
    with pytest.raises(ConfigError, match=match):
        load_config(write(tmp_path, body))


def test_not_json5(tmp_path):
    p = tmp_path / "s.json5"
    p.write_text("{station_id: ")
    with pytest.raises(ConfigError, match="not valid JSON5"):
        load_config(p)


def test_an_optional_setting_may_be_turned_off_with_null(tmp_path):
    cfg = load_config(write(tmp_path, {**GOOD, "drones": [{"id": "a", "set": {"steps_I": None, "steps_II": 200}}]}))
    assert cfg.drones[0].set == {"steps_I": None, "steps_II": 200}


def test_the_nerf_recipe_is_set_by_nested_objects(tmp_path):
    """``set: {nerf: {...}}`` reaches the mission's TrainConfig (an int where a float goes is a float)."""
    from flynerf.ground.station import _mission_config

    body = {**GOOD, "drones": [{"id": "a", "set": {"max_extra": 4, "nerf": {"inner_share": 0.7, "device": "cpu",
                                                                            "model": {"sampler": {"far_ground_m": 30}}}}}]}
    cfg = load_config(write(tmp_path, body))
    m = _mission_config(cfg, cfg.drones[0])
    assert m.max_extra == 4 and m.nerf.inner_share == 0.7 and m.nerf.model.sky_profile == 8
    assert m.nerf.model.sampler.far_ground_m == 30.0 and isinstance(m.nerf.model.sampler.far_ground_m, float)
