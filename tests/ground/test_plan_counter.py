"""The station's plan counter: each drone's numbers rise across missions, restarts and a lost
file, two missions never share a number, and an unreadable file is an error that says so."""

import json
import threading
import time

import pytest

from flynerf.ground.plansend import PlanCounter, PlanError, default_counter_path
from flynerf.onboard.plans import PlanGate, PlanPolicy


def test_numbers_rise_per_drone_across_restarts_and_a_lost_file(tmp_path):
    path = tmp_path / "plan_seq.json"
    gate = PlanGate(PlanPolicy("ground1"))  # the drone's replay check: every number must pass it
    seqs = [PlanCounter(path).next("drone1") for _ in range(3)]  # a new counter each time: a restarted station
    assert seqs == sorted(set(seqs)) and seqs[0] >= int(time.time() * 1000) - 60_000
    for s in seqs:
        assert s > gate.last_seq
        gate.last_seq = s
    assert json.loads(path.read_text())["drone1"] == seqs[-1] == PlanCounter(path).last("drone1")
    assert PlanCounter(path).last("drone2") is None
    path.unlink()  # the station's disk replaced: the clock still numbers above what the drone took
    assert PlanCounter(path).next("drone1") > gate.last_seq - 1000 * 60  # within a minute of the clock


def test_missions_in_threads_never_share_a_number(tmp_path):
    path, got = tmp_path / "plan_seq.json", []
    lock = threading.Lock()

    def take():
        for _ in range(20):
            s = PlanCounter(path).next("drone1")
            with lock:
                got.append(s)

    ts = [threading.Thread(target=take) for _ in range(4)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert len(got) == len(set(got)) == 80 and json.loads(path.read_text())["drone1"] == max(got)


def test_an_unreadable_counter_is_refused_with_its_path(tmp_path):
    path = tmp_path / "plan_seq.json"
    path.write_text('{"drone1": "many"}')
    with pytest.raises(PlanError, match="plan_seq.json is unreadable"):
        PlanCounter(path).next("drone1")
    assert path.read_text() == '{"drone1": "many"}'  # left as it was for the operator to look at


def test_the_default_file_is_in_the_state_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path))
    assert default_counter_path() == tmp_path / "flynerf" / "plan_seq.json"
