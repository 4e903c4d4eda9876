"""Shared fixtures: free loopback ports and child processes that are always stopped."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

import flynerf  # noqa: F401  (before any test imports torch: it sets the OpenMP wait policy)

REPO = Path(__file__).resolve().parents[1]


def optional_module(name: str):
    """Module ``name``, or every test of the calling module skipped with the reason: an optional
    dependency that is missing, or present but unable to load (a system library it needs, such
    as libusb for pyrealsense2, raises OSError, which ``pytest.importorskip`` lets through)."""
    import importlib

    try:
        return importlib.import_module(name)
    except (ImportError, OSError) as e:
        pytest.skip(f"{name} cannot be imported ({type(e).__name__}: {e})", allow_module_level=True)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Procs:
    """Starts ``flynerf`` subcommands as child processes and ends every one it started."""

    def __init__(self, tmp: Path):
        self.tmp = tmp
        self.started: list[subprocess.Popen] = []

    def flynerf(self, *args: str, name: str) -> subprocess.Popen:
        log = open(self.tmp / f"{name}.log", "ab")
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        p = subprocess.Popen([sys.executable, "-m", "flynerf", *args], stdout=log, stderr=subprocess.STDOUT, env=env)
        p.log_path = self.tmp / f"{name}.log"
        self.started.append(p)
        return p

    def stop_all(self) -> None:
        for p in self.started:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 10
        for p in self.started:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)

    def log_tails(self, chars: int = 3000) -> str:
        out = []
        for p in self.started:
            text = p.log_path.read_text(errors="replace") if p.log_path.exists() else ""
            out.append(f"----- {p.log_path.name} (pid {p.pid}, exit {p.poll()}) -----\n{text[-chars:]}")
        return "\n".join(out)


@pytest.fixture(autouse=True)
def _state_home(tmp_path, monkeypatch):
    """Each test's state folder (the station's plan counter) is its own, never the user's."""
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "state"))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """A failed test that started processes shows the tail of each one's log in its report."""
    outcome = yield
    rep = outcome.get_result()
    ps = getattr(item, "funcargs", {}).get("procs")
    if rep.when == "call" and rep.failed and isinstance(ps, Procs):
        rep.sections.append(("child process logs", ps.log_tails()))


@pytest.fixture
def procs(tmp_path):
    ps = Procs(tmp_path)
    yield ps
    ps.stop_all()


@pytest.fixture
def port():
    return free_port()


def wait_for(pred, timeout_s: float, what: str, poll_s: float = 0.05):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
