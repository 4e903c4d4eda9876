"""The deployment's Zenoh configs parse with the real zenoh, the router's access control denies
by default and lets only ground stations query plans and only drones publish frames, and the
shipped router config is the one ``flynerf fleet new`` writes for drone1, drone2 and ground1."""

from pathlib import Path

import json5
import pytest
import zenoh

from flynerf.fleet import _router_config

from ..conftest import REPO

CONFIGS = sorted((REPO / "deploy" / "zenoh").glob("*.json5"))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: Path(p).name)
def test_config_parses(path):
    zenoh.Config.from_file(str(path))


def test_router_acl():
    acl = json5.loads((REPO / "deploy" / "zenoh" / "router.json5").read_text())["access_control"]
    assert acl["enabled"] and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    by_subject = {s: [rules[r] for p in acl["policies"] if s in p["subjects"] for r in p["rules"]]
                  for s in ("drone1", "drone2", "ground1")}

    def may(subject, message, key):
        return any(message in r["messages"] and "ingress" in r["flows"] and key in r["key_exprs"]
                   for r in by_subject[subject])

    assert may("drone1", "put", "flynerf/drone1/frame") and not may("ground1", "put", "flynerf/drone1/frame")
    assert not may("drone2", "put", "flynerf/drone1/frame") and may("drone2", "put", "flynerf/drone2/frame")
    assert all(k.split("/")[1] == d for d in ("drone1", "drone2") for r in by_subject[d] for k in r["key_exprs"])  # own keys only
    assert may("ground1", "query", "flynerf/**") and not may("drone1", "query", "flynerf/drone1/plan")


def test_the_shipped_router_config_is_what_the_fleet_command_writes():
    shipped = json5.loads((REPO / "deploy" / "zenoh" / "router.json5").read_text())
    assert shipped == _router_config(["drone1", "drone2"], ["ground1"], 7447)
    assert all(set(sj) == {"id", "cert_common_names", "usernames"} for sj in shipped["access_control"]["subjects"])
