"""Capture plans signed by their ground station: Ed25519 over the plan's canonical bytes.

Each ground station holds its own private key; each drone holds only the public keys of the
stations it obeys (``flynerf onboard agent --trust STATION.pub``), so what one drone's disk
gives away signs nothing. The canonical bytes are the msgpack encoding of the plan with
``signature`` empty (numbers always floats on the wire), so any change to any field breaks
the signature. ``flynerf keys new`` makes a pair; rotation is a new pair whose public key the
drones trust beside the old one until the station signs with the new.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from .messages import CapturePlan, encode

__all__ = ["SigningKeyError", "new_keypair", "load_private_key", "load_public_key", "public_key_of", "sign_plan",
           "verify_plan"]


class SigningKeyError(ValueError):
    """A key file that is not one; the text says which file and why."""


def new_keypair(private_path: str | Path, public_path: str | Path) -> bytes:
    """Write a new private key (PEM, mode 0600, never overwriting one) and its public key (hex
    text, one line); returns the public key's 32 bytes."""
    private_path, public_path = Path(private_path), Path(public_path)
    key = Ed25519PrivateKey.generate()
    pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
    private_path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd = os.open(private_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise SigningKeyError(f"{private_path} exists: a key is never overwritten (rotate by making a new one beside it)") from None
    with os.fdopen(fd, "wb") as f:
        f.write(pem)
    pub = public_key_of(key)
    public_path.parent.mkdir(parents=True, exist_ok=True)
    public_path.write_text(pub.hex() + "\n")
    return pub


def load_private_key(path: str | Path) -> Ed25519PrivateKey:
    """A station's private key file (PEM, as :func:`new_keypair` writes it)."""
    try:
        key = serialization.load_pem_private_key(Path(path).read_bytes(), password=None)
    except (OSError, ValueError, TypeError) as e:
        raise SigningKeyError(f"plan signing key {path}: not a readable PEM private key ({e})") from None
    if not isinstance(key, Ed25519PrivateKey):
        raise SigningKeyError(f"plan signing key {path}: a {type(key).__name__}, not Ed25519 ('flynerf keys new' makes one)")
    return key


def load_public_key(path: str | Path) -> bytes:
    """A trusted station's public key file: 32 bytes as 64 hex digits."""
    try:
        text = Path(path).read_text().strip()
        raw = bytes.fromhex(text)
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise SigningKeyError(f"trusted key {path}: not 64 hex digits of an Ed25519 public key ({e})") from None
    if len(raw) != 32:
        raise SigningKeyError(f"trusted key {path}: {len(raw)} bytes, an Ed25519 public key has 32")
    return raw


def public_key_of(key: Ed25519PrivateKey) -> bytes:
    return key.public_key().public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)


def _canonical(plan: CapturePlan) -> bytes:
    return encode(dataclasses.replace(plan, signature=None))


def sign_plan(plan: CapturePlan, key: Ed25519PrivateKey) -> CapturePlan:
    return dataclasses.replace(plan, signature=key.sign(_canonical(plan)))


def verify_plan(plan: CapturePlan, trusted: bytes | tuple[bytes, ...] | list[bytes]) -> bool:
    """Whether one of the ``trusted`` public keys (32 bytes each) signed ``plan`` as it is."""
    if plan.signature is None:
        return False
    body = _canonical(plan)
    for raw in (trusted,) if isinstance(trusted, bytes) else trusted:
        try:
            Ed25519PublicKey.from_public_bytes(raw).verify(plan.signature, body)
            return True
        except (InvalidSignature, ValueError):
            continue
    return False
