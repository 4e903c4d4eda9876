"""The router's access-control rules, enforced by a real zenoh router on loopback.

The shipped router authenticates by TLS certificate name and password together
(``tests/deploy/test_fleet.py`` runs it so); here the same rules and policies are bound to
usernames alone, so that the rules are seen apart from TLS: drones may publish frames and
answer plan queries, only a ground station may send a plan, and an unknown peer can do neither."""

import json
import time

import json5
import pytest
import zenoh

from ..conftest import REPO, free_port, wait_for


def router_acl() -> dict:
    """The shipped rules and policies, each subject bound to its username alone (no certificate);
    a second ground station, ground2, joins ground1's policy."""
    acl = json5.loads((REPO / "deploy" / "zenoh" / "router.json5").read_text())["access_control"]
    acl["subjects"] = [{"id": s["id"], "usernames": s["usernames"]} for s in acl["subjects"]]
    acl["subjects"].append({"id": "ground2", "usernames": ["ground2"]})
    for p in acl["policies"]:
        if "ground1" in p["subjects"]:
            p["subjects"].append("ground2")
    return acl


def config(port, tmp_path, user=None):
    c = zenoh.Config()
    c.insert_json5("scouting/multicast/enabled", "false")
    if user is None:
        (tmp_path / "users.txt").write_text("drone1:d1\ndrone2:d2\nground1:g1\nground2:g2\nstranger:s1\n")
        c.insert_json5("mode", '"router"')
        c.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        c.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(tmp_path / "users.txt")))
        c.insert_json5("access_control", json.dumps(router_acl()))
    else:
        pw = {"drone1": "d1", "drone2": "d2", "ground1": "g1", "ground2": "g2", "stranger": "s1"}[user]
        c.insert_json5("mode", '"client"')
        c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        c.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        c.insert_json5("transport/auth/usrpwd/password", json.dumps(pw))
    return c


def check_rules(s, others, forgers, over=""):
    """drone1 answers plan queries and publishes frames; only ground1 gets a plan answer, and
    ``s["ground2" or "ground1"]`` hears only drone1's frame, not the ``forgers``'."""
    frames, overheard = [], {f: [] for f in forgers}
    listener = s.get("ground2") or s["ground1"]
    s["drone1"].declare_queryable("flynerf/drone1/plan", lambda q: q.reply("flynerf/drone1/plan", b"accepted"))
    listener.declare_subscriber("flynerf/drone1/frame", lambda smp: frames.append(smp.payload.to_bytes()))
    for f in forgers:  # a forger answering drone1's plans, or listening to its frames, gets nothing through
        s[f].declare_queryable("flynerf/drone1/plan", lambda q, f=f: q.reply("flynerf/drone1/plan", f"forged by {f}".encode()))
        s[f].declare_subscriber("flynerf/drone1/frame", lambda smp, f=f: overheard[f].append(smp.payload.to_bytes()))
    time.sleep(0.5)

    def plan_replies(user):
        return [r.ok.payload.to_bytes() for r in s[user].get("flynerf/drone1/plan", timeout=1.5) if r.ok is not None]

    wait_for(lambda: plan_replies("ground1") == [b"accepted"], 10, f"the ground station's plan query {over}")
    for other in others:  # (a session's own queryable answers it locally: that is no way through the router)
        assert [r for r in plan_replies(other) if r != f"forged by {other}".encode()] == [], other
    s["drone1"].put("flynerf/drone1/frame", b"real")
    for f in forgers:
        s[f].put("flynerf/drone1/frame", f"forged by {f}".encode())
    wait_for(lambda: b"real" in frames, 5, f"the drone's frame {over}")
    time.sleep(0.5)
    assert frames == [b"real"]
    for f in forgers:
        if not f.startswith("ground"):  # a ground station may listen; a drone or a stranger hears nothing of drone1
            assert b"real" not in overheard[f], (f, overheard[f])
    assert plan_replies("ground1") == [b"accepted"]  # no forged answer reached the station


@pytest.mark.timeout(60)
def test_router_enforces_who_may_do_what(tmp_path):
    port = free_port()
    with zenoh.open(config(port, tmp_path)):
        s = {u: zenoh.open(config(port, tmp_path, u)) for u in ("drone1", "drone2", "ground1", "ground2", "stranger")}
        try:
            check_rules(s, others=("stranger", "drone2"), forgers=("stranger", "ground1", "drone2"))
        finally:
            for x in s.values():
                x.close()
