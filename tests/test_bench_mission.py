"""``flynerf bench mission``'s figures over a panel, from missions' results, and its resume: a
mission whose result is there is not flown again (no simulator is started here)."""

import json

import pytest

from flynerf.bench.mission import main, mission_row, panel_figures


def result(scene, seed, rise, lead_r, lead_f, oracle=None):
    r = {"scene": scene, "seed": seed, "psnr_q10_rise": rise, "psnr_q10_lead_random": lead_r,
         "psnr_q10_lead_farthest": lead_f, "psnr_q10_farthest": 20.0, "wall_s": 400.0}
    return r if oracle is None else {**r, "psnr_q10_oracle": 20.0 + oracle}


def test_panel_figures_are_the_means_the_interval_and_the_oracle_share():
    rows = [mission_row(result("a", 0, 3.0, 1.0, 0.5, 1.0)), mission_row(result("b", 0, 2.0, 2.0, 1.5, 2.0)),
            mission_row(result("c", 1, 4.0, 3.0, -0.5, 1.0))]
    f = panel_figures(rows)
    assert f["missions"] == 3 and f["min_rise_db"] == 2.0
    assert f["mean_lead_random_db"] == 2.0 and f["mean_lead_farthest_db"] == 0.5
    lo, hi = f["ci95_lead_farthest_db"]  # mean 0.5, sd 1, t(0.975, 2) = 4.303: 0.5 -+ 2.484
    assert lo == pytest.approx(-1.984, abs=1e-3) and hi == pytest.approx(2.984, abs=1e-3)
    assert f["oracle_share"] == pytest.approx(0.5 / (4 / 3), abs=1e-3)
    assert panel_figures(rows[:1])["ci95_lead_farthest_db"] is None  # one mission: no interval
    no_oracle = [mission_row(result("a", 0, 3.0, 1.0, 0.5))]
    assert panel_figures(no_oracle)["oracle_share"] is None
    with pytest.raises(ValueError, match="no missions"):
        panel_figures([])


def test_missions_already_flown_are_read_not_flown_again(tmp_path, capsys):
    for seed, lead in ((0, 0.4), (2, -0.2)):
        (tmp_path / f"courtyard-s{seed}").mkdir()
        (tmp_path / f"courtyard-s{seed}" / "demo.json").write_text(json.dumps(result("courtyard", seed, 3.0, 1.0, lead, 1.0)))
    assert main(["--scenes", "courtyard", "--seeds", "0,2", "--out", str(tmp_path), "--json"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.strip().splitlines()]
    assert [r["seed"] for r in lines[:-1]] == [0, 2]
    last = lines[-1]
    assert last["missions"] == 2 and last["mean_lead_farthest_db"] == pytest.approx(0.1) and last["failed"] == []
    for k in ("min_rise_db", "mean_lead_random_db", "mean_lead_farthest_db", "ci95_lead_farthest_db", "oracle_share"):
        assert k in last
    assert not list(tmp_path.glob("*.log"))  # nothing was flown


def test_a_panel_of_unknown_scenes_or_seeds_is_refused(tmp_path):
    with pytest.raises(SystemExit, match="unknown scenes"):
        main(["--scenes", "atlantis", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="whole numbers"):
        main(["--seeds", "0,x", "--out", str(tmp_path)])


def test_a_mission_flown_in_the_other_number_of_flights_is_refused_not_mixed_in(tmp_path):
    (tmp_path / "courtyard-s1").mkdir()
    (tmp_path / "courtyard-s1" / "demo.json").write_text(json.dumps({**result("courtyard", 1, 3.0, 1.0, 0.4), "flights": 2}))
    with pytest.raises(SystemExit, match="flown in 2 flight"):  # one flight, the default; s0 not flown first
        main(["--scenes", "courtyard", "--seeds", "0,1", "--out", str(tmp_path), "--json"])
    assert main(["--scenes", "courtyard", "--seeds", "1", "--flights", "2", "--out", str(tmp_path), "--json"]) == 0
    assert not list(tmp_path.glob("*.log"))
