"""``flynerf fleet new`` makes a fleet's identities, and a real router built from its files
enforces them: mutual TLS and a password per machine, each drone on its own keys only. A
certificate without its password, or one machine's certificate with another's password,
gets nothing through; extending the fleet keeps every identity already made."""

import json
import subprocess
import sys
import time

import pytest
import zenoh

from flynerf.fleet import CONF, make_fleet

from ..conftest import free_port, wait_for
from .test_zenoh_acl import check_rules


def _config(folder, port, edit=None):
    body = json.loads((folder / "zenoh.json5").read_text().replace(CONF, str(folder)))
    ep = body.get("listen", body.get("connect"))
    ep["endpoints"] = [e.rsplit(":", 1)[0] + f":{port}" for e in ep["endpoints"]]
    if "listen" in body:
        ep["endpoints"] = [f"tls/127.0.0.1:{port}"]
    if edit:
        edit(body)
    if body["mode"] == "client":
        body["connect"]["timeout_ms"] = 3000  # a refused client gives up, and says so
    return zenoh.Config.from_json5(json.dumps(body))


def _password_of(folder):
    return json.loads((folder / "zenoh.json5").read_text())["transport"]["auth"]["usrpwd"]["password"]


@pytest.mark.timeout(90)
def test_a_fleet_router_and_its_machines_enforce_identity_and_rules(tmp_path):
    f = make_fleet(tmp_path / "fleet", "localhost", ["drone1", "drone2"], ["ground1"])
    assert (tmp_path / "fleet" / "ca" / "ca-key.pem").stat().st_mode & 0o077 == 0
    assert (f["drone1"] / "tls" / "key.pem").stat().st_mode & 0o077 == 0 and not (f["drone1"] / "ca-key.pem").exists()
    port = free_port()
    with zenoh.open(_config(f["router"], port)):
        s = {n: zenoh.open(_config(f[n], port)) for n in ("drone1", "drone2", "ground1")}
        try:
            check_rules(s, others=("drone2",), forgers=("drone2",), over="with the fleet's identities")

            def wrong_password(body):
                body["transport"]["auth"]["usrpwd"]["password"] = "guessed"

            with pytest.raises(zenoh.ZError):  # drone1's certificate, stolen, without its password
                zenoh.open(_config(f["drone1"], port, wrong_password)).close()

            def drone2_password(body):
                body["transport"]["auth"]["usrpwd"] = {"user": "drone2", "password": _password_of(f["drone2"])}

            # drone1's certificate with drone2's credentials: both valid, neither identity whole
            mixed = zenoh.open(_config(f["drone1"], port, drone2_password))
            try:
                got = []
                s["ground1"].declare_subscriber("flynerf/drone1/status", lambda smp: got.append(smp.payload.to_bytes()))
                s["ground1"].declare_subscriber("flynerf/drone2/status", lambda smp: got.append(smp.payload.to_bytes()))
                time.sleep(0.5)
                mixed.put("flynerf/drone1/status", b"mixed-as-drone1")
                mixed.put("flynerf/drone2/status", b"mixed-as-drone2")
                s["drone2"].put("flynerf/drone2/status", b"real drone2")
                wait_for(lambda: b"real drone2" in got, 5, "drone2's own status")
                time.sleep(0.5)
                assert got == [b"real drone2"], got
            finally:
                mixed.close()
        finally:
            for x in s.values():
                x.close()


def test_extending_a_fleet_keeps_its_identities_and_adds_the_new_ones(tmp_path):
    out = tmp_path / "fleet"
    f = make_fleet(out, "router.lan", ["drone1"], ["ground1"])
    before = {n: ((f[n] / "tls" / "cert.pem").read_bytes(), _password_of(f[n])) for n in ("drone1", "ground1")}
    r = subprocess.run([sys.executable, "-m", "flynerf", "fleet", "new", "--out", str(out), "--router", "router.lan",
                        "--drones", "drone2"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    for n, (cert, pw) in before.items():
        assert (f[n] / "tls" / "cert.pem").read_bytes() == cert and _password_of(f[n]) == pw
    users = (out / "router" / "zenoh-users.txt").read_text().split()
    assert [u.split(":")[0] for u in users] == ["drone1", "drone2", "ground1"]
    acl = json.loads((out / "router" / "zenoh.json5").read_text())["access_control"]
    assert {p["subjects"][0] for p in acl["policies"]} == {"drone1", "drone2", "ground1"}
    for bad, why in ((["--drones", "ground1"], "already in the fleet as a station"),
                     (["--drones", "router"], "reserved"), (["--drones", "drone 3"], "machine name"),
                     (["--router", "elsewhere"], "not 'elsewhere'")):
        args = ["--router", "router.lan", *bad] if bad[0] != "--router" else bad
        r = subprocess.run([sys.executable, "-m", "flynerf", "fleet", "new", "--out", str(out), *args],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode != 0 and why in r.stderr and "Traceback" not in r.stderr, (bad, r.stderr)
