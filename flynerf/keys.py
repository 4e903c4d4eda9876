"""``flynerf keys``: a ground station's plan-signing key pair.

``new`` writes ``DIR/NAME.key`` (the private key, mode 0600: it stays on the station) and
``DIR/NAME.pub`` (its public key: copy it to every drone that obeys the station, for
``flynerf onboard agent --trust``). ``public`` prints the public key of a private key file.
Rotation: make a new pair, give the drones the new ``.pub`` beside the old (``--trust`` twice),
switch the station to the new ``.key``, then drop the old ``.pub`` from the drones.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from flynerf.shared.messages import MessageError, check_id
from flynerf.shared.signing import SigningKeyError, load_private_key, new_keypair, public_key_of

__all__ = ["main"]


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="flynerf keys", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    n = sub.add_parser("new", help="a new key pair: NAME.key (private) and NAME.pub (for the drones)")
    n.add_argument("--name", required=True, help="the station's id, e.g. ground1")
    n.add_argument("--out", type=Path, required=True, help="folder for the two files")
    s = sub.add_parser("public", help="the public key (hex) of a private key file")
    s.add_argument("key", type=Path)
    a = p.parse_args(argv)
    try:
        if a.cmd == "new":
            check_id(a.name, "--name")
            pub = new_keypair(a.out / f"{a.name}.key", a.out / f"{a.name}.pub")
            print(f"{a.out / (a.name + '.key')}: private, keep it on the station\n"
                  f"{a.out / (a.name + '.pub')}: {pub.hex()} — give it to the drones (--trust)")
        else:
            print(public_key_of(load_private_key(a.key)).hex())
    except (SigningKeyError, MessageError) as e:
        raise SystemExit(f"flynerf keys: {e}") from None
    return 0
