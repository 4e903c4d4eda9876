"""The drone's plan gate: origin, signature, freshness, replay and safety, each with a reason."""

import dataclasses

import pytest

from flynerf.onboard.plans import PlanGate, PlanPolicy
from flynerf.shared.messages import CapturePlan, CapturePose, decode, encode
from flynerf.shared.signing import load_key, sign_plan, verify_plan

KEY = bytes(range(1, 33))
NOW = 1_800_000_000.0


def plan(seq=1, poses=None, station="ground1", issued=NOW, speed=2.0, key=KEY):
    p = CapturePlan("d1", f"p{seq}", seq, issued, station,
                    tuple(poses or [CapturePose((5.0, 0.0, 4.0), 90.0, -10.0)]), speed)
    return sign_plan(p, key) if key else p


def gate(tmp_path=None, **kw):
    pol = PlanPolicy(key=KEY, geofence_lo=(-10, -10, 0), geofence_hi=(10, 10, 12), min_alt_m=1.0,
                     keep_out=(((-2, -2, 0), (2, 2, 6)),), **kw)
    return PlanGate(pol, state_path=None if tmp_path is None else tmp_path / "state.json")


def test_signature_round_trip_and_tamper():
    p = plan()
    assert verify_plan(p, KEY) and not verify_plan(p, bytes(32))
    wire = decode(encode(p), CapturePlan)
    assert verify_plan(wire, KEY)
    assert not verify_plan(dataclasses.replace(wire, plan_seq=2), KEY)
    assert not verify_plan(dataclasses.replace(wire, signature=None), KEY)


def test_key_file(tmp_path):
    (tmp_path / "k").write_text(KEY.hex() + "\n")
    assert load_key(tmp_path / "k") == KEY
    (tmp_path / "short").write_text("abcd")
    with pytest.raises(ValueError, match="at least 16"):
        load_key(tmp_path / "short")


@pytest.mark.parametrize("make,reason", [
    (lambda: plan(station="evil"), "unknown station"),
    (lambda: plan(key=None), "unsigned"),
    (lambda: plan(key=bytes(32)), "bad signature"),
    (lambda: plan(issued=NOW - 600), "stale"),
    (lambda: plan(issued=NOW + 60), "from the future"),
    (lambda: plan(speed=9.0), "too fast"),
    (lambda: plan(poses=[CapturePose((50.0, 0.0, 4.0), 0.0, 0.0)]), "outside the geofence"),
    (lambda: plan(poses=[CapturePose((5.0, 0.0, 0.5), 0.0, 0.0)]), "too low"),
    (lambda: plan(poses=[CapturePose((0.0, 0.0, 4.0), 0.0, 0.0)]), "no clearance: pose 0"),
    (lambda: plan(poses=[CapturePose((-5.0, 0.0, 3.0), 0.0, 0.0), CapturePose((5.0, 0.0, 3.0), 0.0, 0.0)]),
     "no clearance: leg"),
    (lambda: plan(poses=[CapturePose((5.0, 0.0, 4.0), 0.0, 0.0)] * 6), "too many poses"),
])
def test_refusals(make, reason):
    g = gate(max_poses=5)
    assert g.check(make(), now_s=NOW).startswith(reason)
    assert sum(g.refused.values()) == 1


def test_good_plan_then_replay_survives_restart(tmp_path):
    g = gate(tmp_path)
    p = plan(seq=3)
    assert g.check(p, start_m=(8, 8, 2), now_s=NOW) == ""
    g.accept(p)
    assert g.check(p, now_s=NOW).startswith("replayed")
    g2 = gate(tmp_path)  # a restarted agent
    assert g2.last_seq == 3
    assert g2.check(plan(seq=2), now_s=NOW).startswith("replayed")
    assert g2.check(plan(seq=4), now_s=NOW) == ""


def test_leg_from_start_through_a_keep_out_box_is_refused():
    g = gate()
    assert g.check(plan(), start_m=(-6, 0, 3), now_s=NOW).startswith("no clearance: leg 0")
