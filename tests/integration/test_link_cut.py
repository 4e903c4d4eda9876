"""Faults of the Zenoh link between drone and ground, through a TCP relay: cut for 10 s
mid-stream (every connection dropped, new ones refused), then restored: every frame arrives,
none twice, and the time to recover is bounded; and stalled while the agent flies a plan (the
connections stay open and forward nothing, as a radio out of range does): the flight goes on
as planned, the vehicle lands, and once the link forwards again every frame reaches the ground."""

import json
import socket
import threading
import time

import pytest

from flynerf.ground.ingest import Ingest
from flynerf.ground.plansend import make_plan, send_plan
from flynerf.onboard.store import CaptureStore
from flynerf.shared.messages import CapturePose
from flynerf.shared.zconfig import ZenohSettings, open_session

from ..conftest import free_port, wait_for
from .test_agent_service import KEY, vehicle_and_agent
from .test_stream import assert_identical, ground_args, on_disk, onboard_args


class Relay:
    """A TCP relay 127.0.0.1:listen -> 127.0.0.1:target that can be cut and restored."""

    def __init__(self, listen: int, target: int):
        self.target = target
        self.up = threading.Event()
        self.up.set()
        self.flowing = threading.Event()  #: cleared: every byte is held back, no connection closed
        self.flowing.set()
        self.conns: list[socket.socket] = []
        self.lock = threading.Lock()
        self.srv = socket.create_server(("127.0.0.1", listen))
        self.srv.settimeout(0.2)
        self.stopped = threading.Event()
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self):
        while not self.stopped.is_set():
            try:
                c, _ = self.srv.accept()
            except (TimeoutError, OSError):
                continue
            if not self.up.is_set():
                c.close()
                continue
            try:
                t = socket.create_connection(("127.0.0.1", self.target))
            except OSError:
                c.close()
                continue
            with self.lock:
                self.conns += [c, t]
            for a, b in ((c, t), (t, c)):
                threading.Thread(target=self._pipe, args=(a, b), daemon=True).start()

    def _pipe(self, a, b):
        try:
            while data := a.recv(65536):
                self.flowing.wait()
                b.sendall(data)
        except OSError:
            pass
        for s in (a, b):
            try:
                s.close()
            except OSError:
                pass

    def cut(self):
        self.up.clear()
        with self.lock:
            for s in self.conns:
                try:
                    s.shutdown(socket.SHUT_RDWR)
                    s.close()
                except OSError:
                    pass
            self.conns = []

    def restore(self):
        self.up.set()

    def stall(self):
        self.flowing.clear()

    def resume(self):
        self.flowing.set()

    def close(self):
        self.stopped.set()
        self.flowing.set()
        self.cut()
        self.srv.close()


@pytest.mark.timeout(180)
def test_link_cut_for_10_s_mid_stream_loses_nothing(procs, tmp_path):
    port_d, port_r = free_port(), free_port()
    store, out, n = tmp_path / "store", tmp_path / "ground", 200
    relay = Relay(port_r, port_d)
    try:
        drone = procs.flynerf(*onboard_args(store, port_d, n, 10, "--wait-ground", "15", "--linger", "90"), name="drone")
        ground = procs.flynerf(*ground_args(out, port_r, "--until-frames", str(n), "--timeout", "150"), name="ground")
        wait_for(lambda: on_disk(out) >= 30, 60, "30 frames before the cut")
        relay.cut()
        at_cut = on_disk(out)
        time.sleep(10)
        assert on_disk(out) <= at_cut + 2, "frames crossed a cut link"
        stored_during = len(list((store / "f1").glob("*.msgpack")))
        relay.restore()
        t0 = time.monotonic()
        wait_for(lambda: on_disk(out) > at_cut + 2, 60, "frames after the link came back")
        recover_s = time.monotonic() - t0
        assert ground.wait(timeout=120) == 0, ground.log_path.read_text()[-2000:]
        assert_identical(store, out, n)  # every frame, once, byte-identical
        stats = json.loads((out / "ingest_stats.json").read_text())
        assert stats["written"] == n and stats["fetched"] > 0, stats
        (tmp_path / "fault.json").write_text(json.dumps({"sent": n, "stored_when_restored": stored_during,
                                                         "in_dataset_at_cut": at_cut, "recover_s": round(recover_s, 1),
                                                         "fetched": stats["fetched"], "duplicates": stats["duplicates"]}))
        print("FAULT", json.dumps({"test": "link cut 10 s", "sent": n, "stored": len(list((store / "f1").glob("*.msgpack"))),
                                   "received": stats["written"], "in_dataset_at_cut": at_cut,
                                   "recover_s": round(recover_s, 1), "fetched": stats["fetched"],
                                   "duplicates": stats["duplicates"]}))
        drone.terminate()
    finally:
        relay.close()


@pytest.mark.timeout(300)
def test_a_link_that_stops_forwarding_while_a_plan_is_flown_holds_nothing_up(procs, tmp_path):
    vport, tport, zport, agent = vehicle_and_agent(procs, tmp_path, survey_poses=3)
    relay_port = free_port()
    relay = Relay(relay_port, zport)
    poses = [CapturePose((8.0, y, 5.0), -90.0, -15.0) for y in (-4.0, 0.0, 4.0)]
    try:
        with open_session(ZenohSettings.loopback(relay_port, listen=False)) as s, Ingest(s, tmp_path / "ground") as ing:
            def st():
                assert agent.poll() is None, agent.log_path.read_text(errors="replace")[-2000:]
                return ing.statuses.get("d1")

            wait_for(lambda: st() and st().state == "waiting_plan", 120, "the survey to end")
            wait_for(lambda: ing.frames("d1", "survey") == 3 and not ing.missing(), 20, "the survey's frames")
            reply = send_plan(s, make_plan("d1", "plan1", 1, "ground1", poses, 3.0, key=KEY), timeout_s=10)
            assert reply.accepted, reply.reason
            relay.stall()  # from here nothing crosses, and nothing is closed
            t0 = time.monotonic()
            wait_for(lambda: CaptureStore(tmp_path / "store").count("plan1") == len(poses), 120,
                     "the plan's captures, stored on board", poll_s=0.5)
            log = agent.log_path
            done = f"plan1: {len(poses)}/{len(poses)} poses, {len(poses)} frames"
            wait_for(lambda: done in log.read_text(errors="replace"), 60, "the plan flight to end (landed)", poll_s=0.5)
            flown_s = time.monotonic() - t0
            assert ing.frames("d1", "plan1") == 0, "frames crossed a stalled link"
            relay.resume()
            wait_for(lambda: st() and st().flight_id == "plan1" and st().state == "waiting_plan", 60,
                     "the agent's status after the stall")
            wait_for(lambda: "d1" in ing.telemetry and not ing.telemetry["d1"].armed and not ing.telemetry["d1"].in_air,
                     30, "telemetry: landed and disarmed")
            wait_for(lambda: ing.frames("d1", "plan1") == len(poses) and not ing.missing(), 60, "every plan frame")
            mode = ing.telemetry["d1"].flight_mode
        assert agent.poll() is None and "aborted" not in agent.log_path.read_text(errors="replace")
        print("FAULT", json.dumps({"test": "link stalled during a plan flight", "captures": len(poses),
                                   "stored_during_stall": len(poses), "stall_to_flight_end_s": round(flown_s, 1),
                                   "received_after": len(poses), "final_mode": mode, "armed": False}))
    finally:
        relay.close()
