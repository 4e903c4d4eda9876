"""The onboard agent's systemd unit verifies cleanly, is hardened, and the agent speaks the
notify protocol (READY, STATUS, watchdog)."""

import configparser
import shutil
import socket
import subprocess

import pytest

from flynerf.onboard import sdnotify

from ..conftest import REPO

UNIT = REPO / "deploy" / "systemd" / "flynerf-agent.service"
GROUND_UNIT = REPO / "deploy" / "systemd" / "flynerf-ground.service"
ROUTER_UNIT = REPO / "deploy" / "systemd" / "flynerf-router.service"


def unit(path=UNIT):
    cp = configparser.ConfigParser(strict=False, interpolation=None)
    cp.optionxform = str
    cp.read(path)
    return cp


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="needs systemd-analyze (Debian's systemd)")
@pytest.mark.parametrize("path", [UNIT, GROUND_UNIT, ROUTER_UNIT], ids=["agent", "ground", "router"])
def test_unit_verifies(tmp_path, path):
    # the unit names the installed venv; verify a copy whose ExecStart is this machine's flynerf
    exe = shutil.which("flynerf")
    assert exe, "flynerf is not on PATH"
    text = path.read_text().replace("/opt/flynerf/venv/bin/flynerf", exe)
    (tmp_path / path.name).write_text(text)
    r = subprocess.run(["systemd-analyze", "verify", "--man=no", str(tmp_path / path.name)],
                       capture_output=True, text=True, timeout=60)
    out = (r.stdout + r.stderr).strip()
    assert r.returncode == 0 and path.name not in out, out


def test_ground_unit_runs_the_station_unprivileged():
    s = unit(GROUND_UNIT)["Service"]
    assert "ground run --config" in s["ExecStart"] and s["Restart"] == "on-failure"
    assert s["User"] != "root" and s["NoNewPrivileges"] == "yes" and s["ProtectSystem"] == "strict"


def test_unit_is_hardened():
    s = unit()["Service"]
    assert s["Type"] == "notify" and int(s["WatchdogSec"]) > 0 and s["Restart"] == "on-failure"
    assert s["User"] != "root" and s["NoNewPrivileges"] == "yes" and s["ProtectSystem"] == "strict"
    assert s["DevicePolicy"] == "closed" and "EnvironmentFile" in s
    assert "--trust" in s["ExecStart"] and "--geofence" in s["ExecStart"] and "--insecure" not in s["ExecStart"]


def test_notify_protocol(tmp_path, monkeypatch):
    assert not sdnotify.notify(READY="1")  # outside systemd: a no-op
    path = str(tmp_path / "notify.sock")
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as s:
        s.bind(path)
        s.settimeout(2)
        monkeypatch.setenv("NOTIFY_SOCKET", path)
        assert sdnotify.notify(READY="1", STATUS="survey")
        assert s.recv(256) == b"READY=1\nSTATUS=survey"
    monkeypatch.setenv("WATCHDOG_USEC", "30000000")
    assert sdnotify.watchdog_period_s() == pytest.approx(10.0)


def test_router_unit_runs_the_fleet_router_unprivileged_from_the_installed_config():
    s = unit(ROUTER_UNIT)["Service"]
    assert s["ExecStart"] == "/opt/flynerf/venv/bin/flynerf fleet router --config /etc/flynerf/router/zenoh.json5"
    assert s["User"] == "flynerf" and s["CapabilityBoundingSet"] == "" and s["NoNewPrivileges"] == "yes"
    ground = (REPO / "deploy" / "install-ground.sh").read_text()
    assert "flynerf-router.service" in ground and "FLYNERF_ROUTER" in ground
