"""Fault: the Zenoh link between drone and ground cut for 10 s mid-stream (both directions,
through a TCP relay that drops every connection and refuses new ones), then restored: every
frame arrives, none twice, and the time to recover is bounded."""

import json
import socket
import threading
import time

import pytest

from ..conftest import free_port, wait_for
from .test_stream import assert_identical, ground_args, on_disk, onboard_args


class Relay:
    """A TCP relay 127.0.0.1:listen -> 127.0.0.1:target that can be cut and restored."""

    def __init__(self, listen: int, target: int):
        self.target = target
        self.up = threading.Event()
        self.up.set()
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

    def close(self):
        self.stopped.set()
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
