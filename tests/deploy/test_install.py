"""The install scripts deploy Zenoh closed by default. Their Zenoh step (deploy/install-zenoh.sh,
run for real into temporary config folders) installs a machine's folder from ``flynerf fleet
new`` and the fleet's router; the installed configs, read by the real zenoh, connect over mutual
TLS with the machine's password. Without a fleet folder it writes the TLS template and says
what is missing; the open peer config comes only with FLYNERF_ZENOH=peer, and with a warning."""

import json
import os
import signal
import subprocess

import json5
import pytest
import zenoh

from flynerf.fleet import make_fleet

from ..conftest import REPO, free_port, wait_for


def _step(conf, name, **env):
    conf.mkdir(exist_ok=True)
    r = subprocess.run(["bash", "deploy/install-zenoh.sh", str(conf), name], cwd=REPO, text=True, capture_output=True,
                       env={**os.environ, **env}, timeout=30)
    return r


def test_both_install_scripts_run_the_zenoh_step():
    for script, args in (("install-ground.sh", '"$CONF" zenoh-client.json5'), ("install-onboard.sh", "/etc/flynerf zenoh.json5 flynerf")):
        assert f"bash deploy/install-zenoh.sh {args}" in (REPO / "deploy" / script).read_text(), script


def test_without_a_fleet_folder_the_tls_template_and_what_is_missing(tmp_path):
    r = _step(tmp_path / "conf", "zenoh-client.json5")
    assert r.returncode == 0, r.stderr
    body = json5.loads((tmp_path / "conf" / "zenoh-client.json5").read_text())
    tls = body["transport"]["link"]["tls"]
    assert body["mode"] == "client" and body["connect"]["endpoints"][0].startswith("tls/")
    assert tls["enable_mtls"] and tls["connect_certificate"] == f"{tmp_path}/conf/tls/cert.pem"
    assert not body["scouting"]["multicast"]["enabled"] and "usrpwd" in body["transport"]["auth"]
    zenoh.Config.from_file(str(tmp_path / "conf" / "zenoh-client.json5"))  # the real zenoh reads it
    assert "flynerf fleet new" in r.stdout and "WARNING" not in r.stdout


def test_the_open_peer_config_only_when_asked_and_with_a_warning(tmp_path):
    r = _step(tmp_path / "conf", "zenoh-client.json5", FLYNERF_ZENOH="peer")
    assert r.returncode == 0 and "WARNING: FLYNERF_ZENOH=peer" in r.stdout
    assert json5.loads((tmp_path / "conf" / "zenoh-client.json5").read_text())["mode"] == "peer"


def test_a_missing_fleet_file_is_refused_with_its_name(tmp_path):
    f = make_fleet(tmp_path / "fleet", "localhost", ["drone1"], ["ground1"])
    (f["drone1"] / "tls" / "key.pem").unlink()
    r = _step(tmp_path / "conf", "zenoh.json5", FLYNERF_FLEET=str(f["drone1"]))
    assert r.returncode != 0 and "key.pem" in r.stderr and "flynerf fleet new" in r.stderr


@pytest.mark.timeout(60)
def test_installed_fleet_configs_connect_over_tls_with_a_password(procs, tmp_path):
    f = make_fleet(tmp_path / "fleet", "localhost", ["drone1"], ["ground1"])
    station, drone = tmp_path / "station", tmp_path / "drone"
    r = _step(station, "zenoh-client.json5", FLYNERF_FLEET=str(f["ground1"]), FLYNERF_ROUTER=str(f["router"]))
    assert r.returncode == 0, r.stderr
    assert "router: flynerf fleet router" in r.stdout
    r = _step(drone, "zenoh.json5", FLYNERF_FLEET=str(f["drone1"]))
    assert r.returncode == 0, r.stderr
    for p in (station / "tls" / "key.pem", station / "zenoh-client.json5", station / "router" / "zenoh-users.txt"):
        assert p.stat().st_mode & 0o007 == 0, p  # nobody else reads a key or a password
    port = free_port()

    def installed(path):
        body = json.loads(path.read_text())
        key = "listen" if body["mode"] == "router" else "connect"
        body[key]["endpoints"] = [f"tls/{'127.0.0.1' if key == 'listen' else 'localhost'}:{port}"]
        assert all(str(path.parent) in v for v in json.dumps(body["transport"]).split('"') if v.endswith(".pem"))
        return body

    router_cfg = station / "router" / "on-test-port.json5"
    router_cfg.write_text(json.dumps(installed(station / "router" / "zenoh.json5")))
    router = procs.flynerf("fleet", "router", "--config", str(router_cfg), name="router")
    wait_for(lambda: "zenoh router" in router.log_path.read_text(), 30, "the router to start")
    with zenoh.open(zenoh.Config.from_json5(json.dumps(installed(station / "zenoh-client.json5")))) as g, \
            zenoh.open(zenoh.Config.from_json5(json.dumps(installed(drone / "zenoh.json5")))) as d:
        got = []
        g.declare_subscriber("flynerf/drone1/status", lambda s: got.append(s.payload.to_bytes()))
        pub = d.declare_publisher("flynerf/drone1/status")
        wait_for(lambda: pub.matching_status.matching, 10, "the station's subscriber, through the router")
        pub.put(b"up")
        wait_for(lambda: got == [b"up"], 10, "the drone's status at the station")
    router.send_signal(signal.SIGTERM)
    assert router.wait(timeout=20) == 0
