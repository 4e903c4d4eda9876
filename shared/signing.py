"""Capture plans signed by their ground station: HMAC-SHA256 over the plan's canonical bytes.

The canonical bytes are the msgpack encoding of the plan with ``signature`` empty, so any
change to any field (poses, sequence, station, issue time) breaks the signature. The key is a
shared secret read from the deployment's key file (never from the repository): the ground
station signs with it, the drone verifies with it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import hmac
from pathlib import Path

from .messages import CapturePlan, encode

__all__ = ["load_key", "sign_plan", "verify_plan", "MIN_KEY_BYTES"]

MIN_KEY_BYTES = 16


def load_key(path: str | Path) -> bytes:
    """A key file: the secret, as raw bytes or hex text (whitespace ignored)."""
    raw = Path(path).read_bytes().strip()
    try:
        key = bytes.fromhex(raw.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = raw
    if len(key) < MIN_KEY_BYTES:
        raise ValueError(f"plan signing key {path} is {len(key)} bytes; at least {MIN_KEY_BYTES} are needed")
    return key


def _digest(plan: CapturePlan, key: bytes) -> bytes:
    return hmac.new(key, encode(dataclasses.replace(plan, signature=None)), hashlib.sha256).digest()


def sign_plan(plan: CapturePlan, key: bytes) -> CapturePlan:
    return dataclasses.replace(plan, signature=_digest(plan, key))


def verify_plan(plan: CapturePlan, key: bytes) -> bool:
    return plan.signature is not None and hmac.compare_digest(plan.signature, _digest(plan, key))
