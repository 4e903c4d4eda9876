"""Zenoh session configuration: defaults, then a JSON5 file, then CLI flags, then overrides.

Defaults are peer mode on whatever Zenoh picks. ``loopback(port)`` gives what the tests use:
listen on (or connect to) ``tcp/127.0.0.1:PORT`` with multicast scouting off, so that test
sessions only ever see each other.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path

import json5

__all__ = ["ZenohSettings", "add_zenoh_args", "settings_from_args", "open_session"]


@dataclass
class ZenohSettings:
    """What a FlyNeRF process needs to open its Zenoh session."""

    mode: str = "peer"
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    multicast_scouting: bool = True
    config_file: Path | None = None
    overrides: list[tuple[str, str]] = field(default_factory=list)

    @classmethod
    def loopback(cls, port: int, *, listen: bool) -> "ZenohSettings":
        ep = [f"tcp/127.0.0.1:{port}"]
        return cls(listen=ep if listen else [], connect=[] if listen else ep, multicast_scouting=False)

    def to_config(self):
        """A ``zenoh.Config`` built in layers: file, then these fields, then KEY=VALUE overrides."""
        import zenoh

        if self.config_file is not None:
            path = Path(self.config_file)
            if not path.is_file():
                raise FileNotFoundError(f"Zenoh config file {path} does not exist")
            try:
                json5.loads(path.read_text())
            except ValueError as e:
                raise ValueError(f"Zenoh config file {path} is not valid JSON5: {e}") from None
            conf = zenoh.Config.from_file(str(path))
        else:
            conf = zenoh.Config()
        if self.mode not in ("peer", "client", "router"):
            raise ValueError(f"Zenoh mode must be peer, client or router, got {self.mode!r}")
        if self.config_file is None or self.mode != "peer":
            conf.insert_json5("mode", json.dumps(self.mode))
        if self.listen:
            conf.insert_json5("listen/endpoints", json.dumps(self.listen))
        if self.connect:
            conf.insert_json5("connect/endpoints", json.dumps(self.connect))
        if not self.multicast_scouting:
            conf.insert_json5("scouting/multicast/enabled", "false")
        for key, value in self.overrides:
            try:
                json5.loads(value)
            except ValueError:
                raise ValueError(f"override {key}={value!r}: the value must be JSON5") from None
            conf.insert_json5(key, value)
        return conf


def add_zenoh_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("Zenoh")
    g.add_argument("--zenoh-config", type=Path, help="Zenoh JSON5 config file (see deploy/zenoh/)")
    g.add_argument("--mode", choices=["peer", "client", "router"], default="peer")
    g.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", help="e.g. tcp/0.0.0.0:7447")
    g.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", help="e.g. tcp/192.168.1.10:7447")
    g.add_argument("--no-multicast-scouting", action="store_true", help="find peers only through --connect")
    g.add_argument("--cfg", action="append", default=[], metavar="KEY:VALUE", help="a Zenoh config override, VALUE in JSON5")


def settings_from_args(a: argparse.Namespace) -> ZenohSettings:
    overrides = []
    for item in a.cfg:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise ValueError(f"--cfg {item!r} must look like KEY:VALUE")
        overrides.append((key, value))
    return ZenohSettings(
        mode=a.mode,
        listen=list(a.listen),
        connect=list(a.connect),
        multicast_scouting=not a.no_multicast_scouting,
        config_file=a.zenoh_config,
        overrides=overrides,
    )


def open_session(settings: ZenohSettings):
    """Open a Zenoh session (a context manager) from settings."""
    import zenoh

    return zenoh.open(settings.to_config())
