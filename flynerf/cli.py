"""The ``flynerf`` command. Each subcommand's module is imported only when it runs, so that
``flynerf onboard ...`` never loads torch, onnxruntime or ``flynerf.ground``."""

from __future__ import annotations

import importlib
import sys

#: subcommand -> (module with ``main(argv)``, one-line help)
COMMANDS = {
    "onboard": ("flynerf.onboard.cli", "the drone side: stream frames, run the agent"),
    "ground": ("flynerf.ground.cli", "the ground station: ingest frames into datasets"),
    "sim": ("flynerf.sim.cli", "the simulated world: scenes, datasets, pictures"),
    "train": ("flynerf.ground.nerf.cli", "train a NeRF on a dataset or sim scene"),
    "render": ("flynerf.ground.nerf.cli", "render a trained NeRF at given poses"),
    "export": ("flynerf.ground.nerf.cli", "export a trained NeRF's point cloud and mesh (PLY)"),
    "evaluator": ("flynerf.ground.evaluator.cli", "the render-quality CNN: dataset, train, export, score"),
    "bench": ("flynerf.bench.cli", "benchmarks that print JSON lines (stream, ...)"),
    "experiment": ("flynerf.experiments.cli", "a mission in simulation, judged against ground truth with baselines"),
    "keys": ("flynerf.keys", "a ground station's plan-signing key pair (new, public)"),
    "fleet": ("flynerf.fleet", "the fleet's Zenoh identities (certificates, passwords, router ACL) and its router"),
    "demo": ("flynerf.demo", "the loopback demo: a simulated drone streams to a ground station"),
}


def usage() -> str:
    lines = ["usage: flynerf COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<10} {help_}" for name, (_, help_) in COMMANDS.items()]
    lines += ["", "flynerf COMMAND --help shows a command's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0
    if argv[0] == "--version":
        from flynerf import __version__

        print(__version__)
        return 0
    entry = COMMANDS.get(argv[0])
    if entry is None:
        print(f"flynerf: unknown command {argv[0]!r}\n\n{usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(entry[0])
    rest = argv if entry[0] == "flynerf.ground.nerf.cli" else argv[1:]
    return int(module.main(rest) or 0)


if __name__ == "__main__":
    sys.exit(main())
