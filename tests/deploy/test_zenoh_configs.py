"""The deployment's Zenoh configs parse with the real zenoh, and the router's access control
denies by default and lets only ground stations query plans and only drones publish frames."""

from pathlib import Path

import json5
import pytest
import zenoh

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
                  for s in ("drone1", "drone2", "ground stations")}

    def may(subject, message, key):
        return any(message in r["messages"] and "ingress" in r["flows"] and key in r["key_exprs"]
                   for r in by_subject[subject])

    assert may("drone1", "put", "flynerf/drone1/frame") and not may("ground stations", "put", "flynerf/drone1/frame")
    assert not may("drone2", "put", "flynerf/drone1/frame") and may("drone2", "put", "flynerf/drone2/frame")
    assert all(k.split("/")[1] == d for d in ("drone1", "drone2") for r in by_subject[d] for k in r["key_exprs"])  # own keys only
    assert may("ground stations", "query", "flynerf/**") and not may("drone1", "query", "flynerf/drone1/plan")
