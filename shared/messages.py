"""Message schemas of the drone <-> ground protocol, with msgpack encode/decode.

Every message is a msgpack map ``{"v": SCHEMA_VERSION, "type": NAME, ...fields}``. Decoding
checks the version, the type, every field's type, shape and range, finite numbers, unit
quaternions and size caps, and raises :class:`MessageError` (a ``ValueError``) that names the
field and what was wrong. Encoders validate too, so a bad message never leaves the process.

Poses are world frame (ENU, metres); a camera pose is the OpenCV camera-to-world transform
given as ``position_m`` and ``quat_wxyz`` (see :mod:`flynerf.shared.geometry`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any, ClassVar

import msgpack
import numpy as np

from . import geometry
from .states import DroneState

__all__ = [
    "SCHEMA_VERSION",
    "MAX_IMAGE_BYTES",
    "MAX_SEQ",
    "MAX_REASON",
    "shown",
    "MAX_IMAGE_SIDE",
    "MessageError",
    "Intrinsics",
    "Frame",
    "Telemetry",
    "CapturePose",
    "CapturePlan",
    "PlanReply",
    "Status",
    "StoreIndex",
    "encode",
    "decode",
]

SCHEMA_VERSION = 1
MAX_IMAGE_BYTES = 24 * 1024 * 1024
MAX_IMAGE_SIDE = 8192
MAX_MESSAGE_BYTES = 2 * MAX_IMAGE_BYTES + 65536
MAX_PLAN_POSES = 1000
#: the highest frame sequence number of a flight (92 hours at 30 frames a second): a gap is
#: looked for below it, so a forged number near 2**53 is refused, not searched
MAX_SEQ = 10_000_000
#: a refusal's reason on the wire, at most
MAX_REASON = 1024
_ID_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-.")


class MessageError(ValueError):
    """A message that cannot be accepted; the text says which field and why."""


def shown(v, limit: int = 60) -> str:
    """``repr(v)`` cut to ``limit`` characters: an error quotes what it refused without
    growing with it (a refusal goes back over the wire, within the reply's own caps)."""
    r = repr(v)
    return r if len(r) <= limit else f"{r[:limit - 3]}...({len(r)} chars)"


# ----------------------------------------------------------------------------- checks


def _num(d: dict, key: str, *, lo: float | None = None, hi: float | None = None) -> float:
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise MessageError(f"field {key!r} must be a number, got {type(v).__name__}")
    v = float(v)
    if not math.isfinite(v):
        raise MessageError(f"field {key!r} must be finite, got {v}")
    if lo is not None and v < lo:
        raise MessageError(f"field {key!r} = {v} is below {lo}")
    if hi is not None and v > hi:
        raise MessageError(f"field {key!r} = {v} is above {hi}")
    return v


def _int(d: dict, key: str, *, lo: int | None = None, hi: int | None = None) -> int:
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, int):
        raise MessageError(f"field {key!r} must be an integer, got {type(v).__name__}")
    if lo is not None and v < lo:
        raise MessageError(f"field {key!r} = {v} is below {lo}")
    if hi is not None and v > hi:
        raise MessageError(f"field {key!r} = {v} is above {hi}")
    return v


def _str(d: dict, key: str, *, max_len: int = 256, ident: bool = False) -> str:
    v = d.get(key)
    if not isinstance(v, str):
        raise MessageError(f"field {key!r} must be a string, got {type(v).__name__}")
    if len(v) > max_len:
        raise MessageError(f"field {key!r} is longer than {max_len} characters")
    if ident:
        check_id(v, key)
    return v


def _bool(d: dict, key: str) -> bool:
    v = d.get(key)
    if not isinstance(v, bool):
        raise MessageError(f"field {key!r} must be a boolean, got {type(v).__name__}")
    return v


def _bytes(d: dict, key: str, *, max_len: int, optional: bool = False) -> bytes | None:
    v = d.get(key)
    if v is None and optional:
        return None
    if not isinstance(v, (bytes, bytearray)):
        raise MessageError(f"field {key!r} must be bytes, got {type(v).__name__}")
    if len(v) == 0:
        raise MessageError(f"field {key!r} is empty")
    if len(v) > max_len:
        raise MessageError(f"field {key!r} is {len(v)} bytes, over the cap of {max_len}")
    return bytes(v)


def _vec(d: dict, key: str, n: int) -> tuple[float, ...]:
    v = d.get(key)
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise MessageError(f"field {key!r} must be a list of {n} numbers")
    out = []
    for i, x in enumerate(v):
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise MessageError(f"field {key!r}[{i}] must be a finite number, got {shown(x)}")
        out.append(float(x))
    return tuple(out)


def _lla(d: dict, key: str) -> tuple[float, float, float]:
    lat, lon, alt = _vec(d, key, 3)
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise MessageError(f"field {key!r} must be latitude in [-90, 90] and longitude in [-180, 180], got {lat}, {lon}")
    if not -1000 <= alt <= 20000:
        raise MessageError(f"field {key!r}: altitude {alt} m is not on this planet's surface or above it")
    return lat, lon, alt


def _quat(d: dict, key: str) -> tuple[float, ...]:
    q = _vec(d, key, 4)
    try:
        return tuple(float(x) for x in geometry.check_quaternion(q))
    except ValueError as e:
        raise MessageError(f"field {key!r}: {e}") from None


def _state(d: dict) -> DroneState:
    v = _str(d, "state", max_len=32)
    try:
        return DroneState(v)
    except ValueError:
        raise MessageError(f"state: {shown(v)} is not a drone state ({', '.join(s.value for s in DroneState)})") from None


def check_id(value: str, what: str = "id") -> str:
    """Drone, flight and plan ids are 1-64 characters of ``[A-Za-z0-9_.-]``, no leading dot."""
    if not isinstance(value, str) or not 1 <= len(value) <= 64:
        raise MessageError(f"{what} must be a string of 1-64 characters, got {shown(value)}")
    if not set(value) <= _ID_CHARS or value.startswith("."):
        raise MessageError(f"{what} {shown(value)} may only use letters, digits, '_', '-' and '.'")
    return value


# ----------------------------------------------------------------------------- schemas


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels, plus OpenCV distortion (k1, k2, p1, p2) when known."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, float, float, float] | None = None

    def to_dict(self) -> dict:
        d = asdict(self)
        d["distortion"] = list(self.distortion) if self.distortion is not None else None
        return d

    @classmethod
    def from_dict(cls, d: Any) -> "Intrinsics":
        if not isinstance(d, dict):
            raise MessageError("field 'intrinsics' must be a map")
        w = _int(d, "width", lo=1, hi=MAX_IMAGE_SIDE)
        h = _int(d, "height", lo=1, hi=MAX_IMAGE_SIDE)
        dist = None if d.get("distortion") is None else _vec(d, "distortion", 4)
        return cls(
            width=w,
            height=h,
            fx=_num(d, "fx", lo=1e-3),
            fy=_num(d, "fy", lo=1e-3),
            cx=_num(d, "cx", lo=-w, hi=2 * w),
            cy=_num(d, "cy", lo=-h, hi=2 * h),
            distortion=dist,
        )

    def scaled(self, factor: float) -> "Intrinsics":
        """Intrinsics of the image resized by ``factor`` (pixel-centre convention)."""
        w, h = max(1, round(self.width * factor)), max(1, round(self.height * factor))
        sx, sy = w / self.width, h / self.height
        return Intrinsics(w, h, self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, self.distortion)


class _Message:
    TYPE: ClassVar[str]

    def to_wire(self) -> dict:
        raise NotImplementedError

    @classmethod
    def from_wire(cls, d: dict):
        raise NotImplementedError


@dataclass(frozen=True)
class Frame(_Message):
    """One captured image with the camera pose measured at its capture time.

    ``image`` is JPEG bytes (colour); ``depth`` optional 16-bit PNG bytes, ``depth_scale_m``
    metres per depth unit. ``t_capture_s`` is the capture clock (Unix seconds).
    """

    TYPE: ClassVar[str] = "frame"
    drone_id: str
    flight_id: str
    seq: int
    t_capture_s: float
    position_m: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    intrinsics: Intrinsics
    image: bytes
    depth: bytes | None = None
    depth_scale_m: float = 0.001
    pose_source: str = "unknown"

    def cam2world(self) -> np.ndarray:
        """OpenCV camera-to-world 4x4."""
        return geometry.pose_matrix(self.position_m, self.quat_wxyz)

    def to_wire(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["intrinsics"] = self.intrinsics.to_dict()
        d["position_m"] = list(self.position_m)
        d["quat_wxyz"] = list(self.quat_wxyz)
        return d

    @classmethod
    def from_wire(cls, d: dict) -> "Frame":
        intr = Intrinsics.from_dict(d.get("intrinsics"))
        image = _bytes(d, "image", max_len=MAX_IMAGE_BYTES)
        if image[:2] != b"\xff\xd8":
            raise MessageError("field 'image' is not JPEG data (no SOI marker)")
        _check_jpeg_size(image, intr)
        depth = _bytes(d, "depth", max_len=MAX_IMAGE_BYTES, optional=True)
        if depth is not None and depth[:8] != b"\x89PNG\r\n\x1a\n":
            raise MessageError("field 'depth' is not PNG data")
        return cls(
            drone_id=_str(d, "drone_id", ident=True),
            flight_id=_str(d, "flight_id", ident=True),
            seq=_int(d, "seq", lo=0, hi=MAX_SEQ),
            t_capture_s=_num(d, "t_capture_s", lo=0),
            position_m=_vec(d, "position_m", 3),
            quat_wxyz=_quat(d, "quat_wxyz"),
            intrinsics=intr,
            image=image,
            depth=depth,
            depth_scale_m=_num(d, "depth_scale_m", lo=1e-6, hi=1.0),
            pose_source=_str(d, "pose_source", max_len=32),
        )


def _check_jpeg_size(image: bytes, intr: Intrinsics) -> None:
    """The JPEG's own header must agree with the declared image size."""
    from .codec import jpeg_size  # local: codec imports messages' error type

    try:
        w, h = jpeg_size(image)
    except ValueError as e:
        raise MessageError(f"field 'image': {e}") from None
    if (w, h) != (intr.width, intr.height):
        raise MessageError(
            f"field 'image' is {w}x{h} but intrinsics say {intr.width}x{intr.height}"
        )


@dataclass(frozen=True)
class Telemetry(_Message):
    """Vehicle state in the world frame; ``quat_wxyz`` is body (FLU) to world."""

    TYPE: ClassVar[str] = "telemetry"
    drone_id: str
    t_s: float
    position_m: tuple[float, float, float]
    velocity_mps: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    battery_pct: float
    armed: bool
    in_air: bool
    flight_mode: str
    origin_lla: tuple[float, float, float] | None = None
    """latitude, longitude (degrees) and altitude (m AMSL) of the world frame's origin, once the
    autopilot has a global fix (what a QGroundControl plan of world positions is anchored to)"""

    def to_wire(self) -> dict:
        d = asdict(self)
        for k in ("position_m", "velocity_mps", "quat_wxyz"):
            d[k] = list(d[k])
        if self.origin_lla is None:
            del d["origin_lla"]
        else:
            d["origin_lla"] = list(self.origin_lla)
        return d

    @classmethod
    def from_wire(cls, d: dict) -> "Telemetry":
        return cls(
            drone_id=_str(d, "drone_id", ident=True),
            t_s=_num(d, "t_s", lo=0),
            position_m=_vec(d, "position_m", 3),
            velocity_mps=_vec(d, "velocity_mps", 3),
            quat_wxyz=_quat(d, "quat_wxyz"),
            battery_pct=_num(d, "battery_pct", lo=0, hi=100),
            armed=_bool(d, "armed"),
            in_air=_bool(d, "in_air"),
            flight_mode=_str(d, "flight_mode", max_len=32),
            origin_lla=_lla(d, "origin_lla") if d.get("origin_lla") is not None else None,
        )


@dataclass(frozen=True)
class CapturePose:
    """Where to take one extra image: world position, camera heading and elevation."""

    position_m: tuple[float, float, float]
    yaw_deg: float
    pitch_deg: float = 0.0
    capture: bool = True  #: False: a transit waypoint (a detour around an obstacle), no image

    def to_dict(self) -> dict:
        # numbers as floats: an int where a float goes would encode otherwise, and a signature over
        # the bytes would not verify once the receiver has read it as a float
        return {"position_m": [float(x) for x in self.position_m], "yaw_deg": float(self.yaw_deg),
                "pitch_deg": float(self.pitch_deg), "capture": self.capture}

    @classmethod
    def from_dict(cls, d: Any, i: int) -> "CapturePose":
        if not isinstance(d, dict):
            raise MessageError(f"poses[{i}] must be a map")
        try:
            return cls(
                position_m=_vec(d, "position_m", 3),
                yaw_deg=_num(d, "yaw_deg", lo=-360, hi=360),
                pitch_deg=_num(d, "pitch_deg", lo=-90, hi=90),
                capture=_bool(d, "capture") if "capture" in d else True,
            )
        except MessageError as e:
            raise MessageError(f"poses[{i}]: {e}") from None


@dataclass(frozen=True)
class CapturePlan(_Message):
    """An ordered list of capture poses for one drone, issued by a ground station.

    ``plan_seq`` increases with every plan a station issues (replay protection);
    ``signature`` authenticates the rest of the message (see the deploy docs).
    """

    TYPE: ClassVar[str] = "capture_plan"
    drone_id: str
    plan_id: str
    plan_seq: int
    issued_at_s: float
    station_id: str
    poses: tuple[CapturePose, ...]
    speed_mps: float = 1.0
    signature: bytes | None = None

    def to_wire(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["poses"] = [p.to_dict() for p in self.poses]
        d["issued_at_s"], d["speed_mps"] = float(self.issued_at_s), float(self.speed_mps)  # canonical, as the poses'
        return d

    @classmethod
    def from_wire(cls, d: dict) -> "CapturePlan":
        poses = d.get("poses")
        if not isinstance(poses, (list, tuple)) or not poses:
            raise MessageError("field 'poses' must be a non-empty list")
        if len(poses) > MAX_PLAN_POSES:
            raise MessageError(f"field 'poses' has {len(poses)} entries, over the cap of {MAX_PLAN_POSES}")
        return cls(
            drone_id=_str(d, "drone_id", ident=True),
            plan_id=_str(d, "plan_id", ident=True),
            plan_seq=_int(d, "plan_seq", lo=0, hi=2**53),
            issued_at_s=_num(d, "issued_at_s", lo=0),
            station_id=_str(d, "station_id", ident=True),
            poses=tuple(CapturePose.from_dict(p, i) for i, p in enumerate(poses)),
            speed_mps=_num(d, "speed_mps", lo=0.01, hi=30),
            signature=_bytes(d, "signature", max_len=1024, optional=True),
        )


@dataclass(frozen=True)
class PlanReply(_Message):
    """The drone's answer to a CapturePlan: accepted or refused, with the reason."""

    TYPE: ClassVar[str] = "plan_reply"
    drone_id: str
    plan_id: str
    accepted: bool
    reason: str = ""

    def __post_init__(self):  # a reason quoting what it refused still fits the reply's cap
        if isinstance(self.reason, str) and len(self.reason) > MAX_REASON:
            object.__setattr__(self, "reason", self.reason[:MAX_REASON - 14] + " ...(cut off)")

    def to_wire(self) -> dict:
        return asdict(self)

    @classmethod
    def from_wire(cls, d: dict) -> "PlanReply":
        return cls(
            drone_id=_str(d, "drone_id", ident=True),
            plan_id=_str(d, "plan_id", max_len=64),
            accepted=_bool(d, "accepted"),
            reason=_str(d, "reason", max_len=MAX_REASON),
        )


@dataclass(frozen=True)
class Status(_Message):
    """The onboard agent's state, and how far its capture store goes for the current flight.

    ``last_seq`` is the highest stored sequence number of ``flight_id`` (-1 when none), so a
    ground station can notice frames it never saw at the tail of a flight.
    """

    TYPE: ClassVar[str] = "status"
    drone_id: str
    t_s: float
    state: DroneState
    flight_id: str = ""
    last_seq: int = -1
    frames_stored: int = 0
    message: str = ""
    link_errors: int = 0  #: queries the drone's link failed to answer since it started (any payload, any bug)
    planned: int = 0  #: captures the current flight plans (0: not known), so a station can pace its work

    def __post_init__(self):
        object.__setattr__(self, "state", _state({"state": self.state}))

    def to_wire(self) -> dict:
        return {**asdict(self), "state": self.state.value}

    @classmethod
    def from_wire(cls, d: dict) -> "Status":
        flight = _str(d, "flight_id", max_len=64)
        if flight:
            check_id(flight, "flight_id")
        return cls(
            drone_id=_str(d, "drone_id", ident=True),
            t_s=_num(d, "t_s", lo=0),
            state=_state(d),
            flight_id=flight,
            last_seq=_int(d, "last_seq", lo=-1, hi=MAX_SEQ),
            frames_stored=_int(d, "frames_stored", lo=0, hi=MAX_SEQ + 1),
            message=_str(d, "message", max_len=1024),
            link_errors=_int({"link_errors": d.get("link_errors", 0)}, "link_errors", lo=0, hi=2**53),
            planned=_int({"planned": d.get("planned", 0)}, "planned", lo=0, hi=MAX_SEQ),
        )


@dataclass(frozen=True)
class StoreIndex(_Message):
    """The sequence numbers the drone holds for one flight (the answer to an index query)."""

    TYPE: ClassVar[str] = "store_index"
    drone_id: str
    flight_id: str
    seqs: tuple[int, ...] = field(default_factory=tuple)

    def to_wire(self) -> dict:
        return {"drone_id": self.drone_id, "flight_id": self.flight_id, "seqs": list(self.seqs)}

    @classmethod
    def from_wire(cls, d: dict) -> "StoreIndex":
        seqs = d.get("seqs")
        if not isinstance(seqs, (list, tuple)) or not all(
            isinstance(s, int) and not isinstance(s, bool) and 0 <= s <= MAX_SEQ for s in seqs
        ):
            raise MessageError(f"field 'seqs' must be a list of integers in [0, {MAX_SEQ}]")
        return cls(
            drone_id=_str(d, "drone_id", ident=True),
            flight_id=_str(d, "flight_id", ident=True),
            seqs=tuple(seqs),
        )


_TYPES: dict[str, type[_Message]] = {
    c.TYPE: c for c in (Frame, Telemetry, CapturePlan, PlanReply, Status, StoreIndex)
}


def encode(msg: _Message) -> bytes:
    """Validate ``msg`` and pack it as a msgpack map with the schema version."""
    wire = msg.to_wire()
    body = {"v": SCHEMA_VERSION, "type": msg.TYPE, **wire}
    raw = msgpack.packb(body, use_bin_type=True)
    type(msg).from_wire(msgpack.unpackb(raw, raw=False))  # the same checks a receiver makes
    return raw


def decode(raw: bytes, expect: type[_Message] | None = None, *, drone_id: str | None = None):
    """Unpack and validate one message; ``expect`` pins its type, ``drone_id`` the sender.

    ``drone_id`` is the id taken from the key expression the message arrived on: a message
    whose own ``drone_id`` disagrees with its key is refused.
    """
    if not isinstance(raw, (bytes, bytearray, memoryview)):
        raise MessageError(f"message must be bytes, got {type(raw).__name__}")
    if len(raw) > MAX_MESSAGE_BYTES:
        raise MessageError(f"message is {len(raw)} bytes, over the cap of {MAX_MESSAGE_BYTES}")
    try:
        d = msgpack.unpackb(bytes(raw), raw=False, strict_map_key=True)
    except Exception as e:  # msgpack raises several types for truncated / garbage input
        raise MessageError(f"not a msgpack message ({type(e).__name__}: {e})") from None
    if not isinstance(d, dict):
        raise MessageError(f"message must be a map, got {type(d).__name__}")
    v = d.get("v")
    if v != SCHEMA_VERSION:
        raise MessageError(f"schema version {shown(v)} is not supported (this side speaks {SCHEMA_VERSION})")
    name = d.get("type")
    cls = _TYPES.get(name) if isinstance(name, str) else None
    if cls is None:
        raise MessageError(f"unknown message type {shown(name)}")
    if expect is not None and cls is not expect:
        raise MessageError(f"expected a {expect.TYPE!r} message, got {shown(name)}")
    msg = cls.from_wire(d)
    if drone_id is not None and getattr(msg, "drone_id", drone_id) != drone_id:
        raise MessageError(f"message says drone {msg.drone_id!r} but arrived on the key of {drone_id!r}")
    return msg
