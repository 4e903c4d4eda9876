"""The drone's plan gate: origin, signature, freshness, replay and safety, each with a reason."""

import dataclasses

import pytest

from flynerf.onboard.plans import PlanGate, PlanPolicy
from flynerf.shared.messages import CapturePlan, CapturePose, decode, encode
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from flynerf.shared.signing import (SigningKeyError, load_private_key, load_public_key, new_keypair, public_key_of,
                                    sign_plan, verify_plan)

KEY = Ed25519PrivateKey.generate()  #: the station's
PUB = public_key_of(KEY)  #: what the drone trusts
NOW = 1_800_000_000.0


def plan(seq=1, poses=None, station="ground1", issued=NOW, speed=2.0, key=KEY):
    p = CapturePlan("d1", f"p{seq}", seq, issued, station,
                    tuple(poses or [CapturePose((5.0, 0.0, 4.0), 90.0, -10.0)]), speed)
    return sign_plan(p, key) if key else p


def gate(tmp_path=None, **kw):
    pol = PlanPolicy(trusted=(PUB,), geofence_lo=(-10, -10, 0), geofence_hi=(10, 10, 12), min_alt_m=1.0,
                     keep_out=(((-2, -2, 0), (2, 2, 6)),), **kw)
    return PlanGate(pol, state_path=None if tmp_path is None else tmp_path / "state.json")


def test_signature_round_trip_and_tamper():
    p = plan()
    other = public_key_of(Ed25519PrivateKey.generate())
    assert verify_plan(p, PUB) and not verify_plan(p, other) and verify_plan(p, (other, PUB))  # rotation: either
    wire = decode(encode(p), CapturePlan)
    assert verify_plan(wire, PUB)
    assert not verify_plan(dataclasses.replace(wire, plan_seq=2), PUB)
    assert not verify_plan(dataclasses.replace(wire, signature=None), PUB)
    assert not verify_plan(dataclasses.replace(wire, signature=b"\x00" * 64), PUB)


def test_key_files_and_what_is_refused(tmp_path):
    """``new_keypair`` writes the private key 0600 and never over another; the drone's file holds
    the public key only, which cannot sign; files that are not keys are refused with the path."""
    pub = new_keypair(tmp_path / "g.key", tmp_path / "g.pub")
    assert (tmp_path / "g.key").stat().st_mode & 0o777 == 0o600
    assert load_public_key(tmp_path / "g.pub") == pub and public_key_of(load_private_key(tmp_path / "g.key")) == pub
    assert "PRIVATE" not in (tmp_path / "g.pub").read_text()
    with pytest.raises(SigningKeyError, match="exists: a key is never overwritten"):
        new_keypair(tmp_path / "g.key", tmp_path / "g2.pub")
    (tmp_path / "short.pub").write_text("abcd")
    with pytest.raises(SigningKeyError, match="short.pub: 2 bytes, an Ed25519 public key has 32"):
        load_public_key(tmp_path / "short.pub")
    (tmp_path / "hmac.key").write_text("0" * 64)  # an old shared secret
    with pytest.raises(SigningKeyError, match="hmac.key: not a readable PEM private key"):
        load_private_key(tmp_path / "hmac.key")
    signed = sign_plan(plan(key=None), load_private_key(tmp_path / "g.key"))
    assert verify_plan(signed, load_public_key(tmp_path / "g.pub")) and not verify_plan(signed, PUB)


@pytest.mark.parametrize("make,reason", [
    (lambda: plan(station="evil"), "unknown station"),
    (lambda: plan(key=None), "unsigned"),
    (lambda: plan(key=Ed25519PrivateKey.generate()), "bad signature"),  # another station's key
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


def test_the_keys_command_makes_a_pair_and_prints_a_public_key(tmp_path, capsys):
    from flynerf.keys import main

    assert main(["new", "--name", "ground1", "--out", str(tmp_path)]) == 0
    pub = load_public_key(tmp_path / "ground1.pub")
    assert pub.hex() in capsys.readouterr().out
    assert main(["public", str(tmp_path / "ground1.key")]) == 0
    assert capsys.readouterr().out.strip() == pub.hex()
    with pytest.raises(SystemExit, match="flynerf keys: .*exists: a key is never overwritten"):
        main(["new", "--name", "ground1", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="flynerf keys: --name 'a/b' may only use"):
        main(["new", "--name", "a/b", "--out", str(tmp_path)])


def test_the_agent_does_not_start_without_a_trusted_key_unless_told_it_is_insecure(tmp_path):
    from flynerf.onboard.cli import main

    with pytest.raises(SystemExit, match="no --trust STATION.pub: the agent flies only plans its ground station signed"):
        main(["agent", "--store", str(tmp_path / "store"), "--camera", "sim", "--sim-scene", "courtyard"])
    (tmp_path / "bad.pub").write_text("zz")
    with pytest.raises(SystemExit, match="trusted key .*bad.pub: not 64 hex digits"):
        main(["agent", "--store", str(tmp_path / "store"), "--trust", str(tmp_path / "bad.pub")])
    assert not (tmp_path / "store").exists()  # refused before anything was made


def test_a_plan_that_does_not_fit_the_battery_is_refused_with_what_it_needs():
    from flynerf.shared.energy import EnergyModel, plan_cost

    gate = PlanGate(PlanPolicy(geofence_lo=(-50.0, -50.0, 1.0), geofence_hi=(50.0, 50.0, 40.0)))
    poses = tuple(CapturePose((40.0 * (-1) ** i, 0.0, 5.0), 0.0, 0.0) for i in range(10))  # ~760 m
    plan = CapturePlan("d1", "p1", 1, 1000.0, "ground1", poses, 3.0)
    path, flight_s = plan_cost((0.0, 0.0, 1.0), [p.position_m for p in poses], 10, 3.0)
    need = EnergyModel().pct(flight_s, path)
    assert 25 < need < 60
    assert gate.check(plan, (0.0, 0.0, 0.0), now_s=1000.0, battery_pct=100.0) == ""
    reason = gate.check(plan, (0.0, 0.0, 0.0), now_s=1000.0, battery_pct=need + 20)  # under the 25% reserve
    assert reason.startswith("over the battery") and f"needs {need:.0f}%" in reason and "25% kept" in reason
    assert gate.check(plan, (0.0, 0.0, 0.0), now_s=1000.0, battery_pct=need + 26) == ""
    unchecked = PlanGate(PlanPolicy(geofence_lo=(-50.0, -50.0, 1.0), geofence_hi=(50.0, 50.0, 40.0), energy=None))
    assert unchecked.check(plan, (0.0, 0.0, 0.0), now_s=1000.0, battery_pct=1.0) == ""
