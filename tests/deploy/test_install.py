"""The install scripts deploy Zenoh closed by default: the ground script's Zenoh step, run for
real into a temporary config folder, writes the mutual-TLS client config (certificates under
that folder, parsed by the real zenoh); the open peer config only with FLYNERF_ZENOH=peer, and
then with a warning. The onboard script's step is the same, for /etc/flynerf (root only)."""

import os
import re
import subprocess

import json5
import zenoh

from ..conftest import REPO


def _zenoh_step(script: str) -> str:
    text = (REPO / "deploy" / script).read_text()
    m = re.search(r"^# Zenoh closed by default.*?^fi$", text, re.S | re.M)
    assert m, f"{script} has no Zenoh step"
    return m.group(0)


def _run_ground_step(tmp_path, **env):
    conf = tmp_path / "conf"
    conf.mkdir()
    r = subprocess.run(["bash", "-euo", "pipefail", "-c", _zenoh_step("install-ground.sh")], cwd=REPO, text=True,
                       capture_output=True, env={**os.environ, "CONF": str(conf), **env}, timeout=30)
    assert r.returncode == 0, r.stderr
    return conf, r.stdout


def test_the_ground_install_writes_the_tls_client_config_by_default(tmp_path):
    conf, out = _run_ground_step(tmp_path)
    body = json5.loads((conf / "zenoh-client.json5").read_text())
    tls = body["transport"]["link"]["tls"]
    assert body["mode"] == "client" and body["connect"]["endpoints"][0].startswith("tls/")
    assert tls["enable_mtls"] and tls["connect_certificate"] == f"{conf}/tls/station-cert.pem"
    assert not body["scouting"]["multicast"]["enabled"]
    zenoh.Config.from_file(str(conf / "zenoh-client.json5"))  # the real zenoh reads it
    assert "station-cert.pem" in out and "WARNING" not in out


def test_the_open_peer_config_only_when_asked_and_with_a_warning(tmp_path):
    conf, out = _run_ground_step(tmp_path, FLYNERF_ZENOH="peer")
    assert "WARNING: FLYNERF_ZENOH=peer" in out
    assert json5.loads((conf / "zenoh-client.json5").read_text())["mode"] == "peer"
    onboard = _zenoh_step("install-onboard.sh")
    assert 'FLYNERF_ZENOH:-tls}" = peer' in onboard and "client-tls.json5" in onboard
