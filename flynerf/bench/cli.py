"""``flynerf bench NAME ...``: each benchmark prints one JSON line."""

from __future__ import annotations

import importlib
import sys

BENCHES = {
    "stream": "flynerf.bench.stream",
    "nerf": "flynerf.bench.nerf",
    "survey": "flynerf.bench.survey",
    "evaluator": "flynerf.bench.evaluator",
    "mission": "flynerf.bench.mission",
}


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in BENCHES:
        print("usage: flynerf bench {" + ",".join(BENCHES) + "} [--help]", file=sys.stderr)
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    return int(importlib.import_module(BENCHES[argv[0]]).main(argv[1:]) or 0)
