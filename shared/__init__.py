"""The protocol and geometry that the drone and the ground station share.

Pure Python + numpy + msgpack: importable on the drone, never imports torch.
"""

from . import geometry, keys, messages
from .messages import (
    SCHEMA_VERSION,
    CapturePlan,
    CapturePose,
    Frame,
    Intrinsics,
    MessageError,
    PlanReply,
    Status,
    StoreIndex,
    Telemetry,
    decode,
    encode,
)

__all__ = [
    "geometry",
    "keys",
    "messages",
    "SCHEMA_VERSION",
    "CapturePlan",
    "CapturePose",
    "Frame",
    "Intrinsics",
    "MessageError",
    "PlanReply",
    "Status",
    "StoreIndex",
    "Telemetry",
    "decode",
    "encode",
]
