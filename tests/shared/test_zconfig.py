import json

import pytest
import zenoh

from flynerf.shared.zconfig import ZenohSettings
from flynerf.shared.keys import drone_of


def test_file_then_flags_then_overrides(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "peer", // a comment\n listen: { endpoints: ["tcp/127.0.0.1:0"] } }')
    s = ZenohSettings(config_file=f, connect=["tcp/127.0.0.1:7999"], multicast_scouting=False,
                      overrides=[("scouting/gossip/enabled", "false")])
    conf = s.to_config()
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7999"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("scouting/gossip/enabled")) is False


def test_bad_config_is_explained(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        ZenohSettings(config_file=tmp_path / "none.json5").to_config()
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(ValueError, match="not valid JSON5"):
        ZenohSettings(config_file=bad).to_config()
    with pytest.raises(ValueError, match="must be JSON5"):
        ZenohSettings(overrides=[("mode", "peer")]).to_config()


def test_shipped_configs_load():
    from pathlib import Path

    for f in (Path(__file__).resolve().parents[2] / "deploy" / "zenoh").glob("*.json5"):
        ZenohSettings(config_file=f).to_config()


def test_loopback_sessions_meet():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with zenoh.open(ZenohSettings.loopback(port, listen=True).to_config()) as a, \
            zenoh.open(ZenohSettings.loopback(port, listen=False).to_config()) as b:
        sub = b.declare_subscriber("flynerf/d1/status")
        pub = a.declare_publisher("flynerf/d1/status")
        import time

        deadline = time.monotonic() + 10
        while not pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.02)
        pub.put(b"x")
        sample = sub.recv()
        assert drone_of(str(sample.key_expr)) == "d1"
