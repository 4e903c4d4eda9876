"""Frames and conventions that the drone and the ground station share, written down once.

World frame
    Right-handed, x east, y north, z up (ENU), metres. Every pose in a message is in it.
Autopilot frame
    PX4 / MAVSDK local NED: x north, y east, z down, metres. ``world_from_ned`` converts.
Camera frames
    *OpenCV* (what images follow): x right, y down, z forward. *OpenGL* (what nerfstudio's
    ``transforms.json`` stores): x right, y up, z back. ``cam2world`` matrices in messages are
    OpenCV camera-to-world; ``opengl_from_opencv_c2w`` converts for ``transforms.json``.
Quaternions
    Order (w, x, y, z), Hamilton product, unit norm; a quaternion ``q_a2b`` rotates vectors
    from frame a into frame b.
Yaw / pitch
    Camera yaw is the compass heading of the optical axis in degrees (0 = north, 90 = east,
    as the autopilot counts it); pitch is the elevation of the optical axis in degrees
    (0 = level, -90 = straight down).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "NED2WORLD",
    "OPENCV2OPENGL",
    "check_quaternion",
    "check_rotation",
    "matrix_from_quat",
    "quat_from_matrix",
    "quat_multiply",
    "world_from_ned",
    "ned_from_world",
    "level_body2world",
    "pose_matrix",
    "pose_from_matrix",
    "opengl_from_opencv_c2w",
    "opencv_from_opengl_c2w",
    "slerp",
    "interpolate_pose",
    "look_at_cam2world",
    "cam2world_from_yaw_pitch",
    "yaw_pitch_from_cam2world",
    "distort",
    "undistort",
    "nearest_point_to_lines",
]

#: Rotation taking NED coordinates to ENU world coordinates (swap x/y, flip z).
NED2WORLD = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: Axis flip between the OpenCV and OpenGL camera frames (its own inverse).
OPENCV2OPENGL = np.diag([1.0, -1.0, -1.0])


def check_quaternion(q, tol: float = 1e-3) -> np.ndarray:
    """Return ``q`` as a float array of shape (4,) or raise ValueError if it is not unit."""
    q = np.asarray(q, dtype=float)
    if q.shape != (4,):
        raise ValueError(f"quaternion must have shape (4,), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError(f"quaternion has non-finite entries: {q.tolist()}")
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > tol:
        raise ValueError(f"quaternion is not unit (norm {n:.6f}): {q.tolist()}")
    return q / n


def check_rotation(r, tol: float = 1e-5) -> np.ndarray:
    """Return ``r`` as a (3, 3) float array or raise ValueError if it is not a rotation."""
    r = np.asarray(r, dtype=float)
    if r.shape != (3, 3):
        raise ValueError(f"rotation must have shape (3, 3), got {r.shape}")
    if not np.all(np.isfinite(r)):
        raise ValueError("rotation has non-finite entries")
    if np.abs(r @ r.T - np.eye(3)).max() > tol or np.linalg.det(r) < 0:
        raise ValueError("matrix is not a proper rotation")
    return r


def matrix_from_quat(q) -> np.ndarray:
    """Rotation matrix (3, 3) from a unit quaternion (w, x, y, z)."""
    w, x, y, z = check_quaternion(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_from_matrix(r) -> np.ndarray:
    """Unit quaternion (w, x, y, z) with w >= 0 from a rotation matrix (Shepperd's method)."""
    m = check_rotation(r, tol=1e-4)
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def quat_multiply(a, b) -> np.ndarray:
    """Hamilton product ``a * b`` (apply b first, then a)."""
    aw, ax, ay, az = np.asarray(a, dtype=float)
    bw, bx, by, bz = np.asarray(b, dtype=float)
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def world_from_ned(v_ned) -> np.ndarray:
    """Point or vector(s) (..., 3) in the autopilot's NED frame -> world ENU."""
    return np.asarray(v_ned, dtype=float) @ NED2WORLD.T


def ned_from_world(v_world) -> np.ndarray:
    """Point or vector(s) (..., 3) in world ENU -> the autopilot's NED frame."""
    return np.asarray(v_world, dtype=float) @ NED2WORLD  # NED2WORLD is its own inverse


def level_body2world(heading_rad: float) -> np.ndarray:
    """Rotation (3x3) body FLU -> world ENU of a level vehicle heading ``heading_rad`` from
    north (clockwise, the autopilot's yaw): its columns are forward, left, up in the world."""
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    return np.array([[s, -c, 0.0], [c, s, 0.0], [0.0, 0.0, 1.0]])


def frame_to_world(x: float, y: float, z: float, yaw_deg: float) -> np.ndarray:
    """4x4 taking a frame whose origin lies at (x, y, z) in the world and which is turned
    ``yaw_deg`` about up (counter-clockwise) into the world frame (e.g. a mocap room's)."""
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    t = np.eye(4)
    t[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    t[:3, 3] = [x, y, z]
    return t


def pose_matrix(position_m, quat_wxyz) -> np.ndarray:
    """4x4 homogeneous transform from a translation and a unit quaternion."""
    t = np.eye(4)
    t[:3, :3] = matrix_from_quat(quat_wxyz)
    t[:3, 3] = np.asarray(position_m, dtype=float)
    return t


def pose_from_matrix(t) -> tuple[np.ndarray, np.ndarray]:
    """(position_m, quat_wxyz) from a 4x4 rigid transform."""
    t = np.asarray(t, dtype=float)
    if t.shape != (4, 4):
        raise ValueError(f"pose matrix must have shape (4, 4), got {t.shape}")
    return t[:3, 3].copy(), quat_from_matrix(t[:3, :3])


def opengl_from_opencv_c2w(c2w_cv) -> np.ndarray:
    """OpenCV camera-to-world (4x4 or 3x4) -> OpenGL camera-to-world as nerfstudio stores it."""
    out = np.array(c2w_cv, dtype=float, copy=True)
    out[:3, :3] = out[:3, :3] @ OPENCV2OPENGL
    return out


def opencv_from_opengl_c2w(c2w_gl) -> np.ndarray:
    """OpenGL camera-to-world (nerfstudio ``transform_matrix``) -> OpenCV camera-to-world."""
    return opengl_from_opencv_c2w(c2w_gl)  # the flip is an involution


def slerp(q0, q1, u: float) -> np.ndarray:
    """Spherical linear interpolation between unit quaternions, ``u`` in [0, 1]."""
    q0 = check_quaternion(q0)
    q1 = check_quaternion(q1)
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + u * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    s = np.sin(theta)
    return (np.sin((1 - u) * theta) * q0 + np.sin(u * theta) * q1) / s


def interpolate_pose(times_s, positions_m, quats_wxyz, t_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Pose at time ``t_s`` from time-sorted samples: linear in position, slerp in rotation.

    Outside the sampled interval the nearest sample is returned (no extrapolation): a pose
    source must cover the capture time, and the caller decides how stale is too stale.
    """
    times = np.asarray(times_s, dtype=float)
    if times.ndim != 1 or len(times) == 0:
        raise ValueError("need at least one pose sample")
    if np.any(np.diff(times) < 0):
        raise ValueError("pose samples must be sorted by time")
    pos = np.asarray(positions_m, dtype=float)
    quats = np.asarray(quats_wxyz, dtype=float)
    if t_s <= times[0]:
        return pos[0].copy(), check_quaternion(quats[0])
    if t_s >= times[-1]:
        return pos[-1].copy(), check_quaternion(quats[-1])
    i = int(np.searchsorted(times, t_s, side="right")) - 1
    dt = times[i + 1] - times[i]
    u = 0.0 if dt <= 0 else (t_s - times[i]) / dt
    return pos[i] + u * (pos[i + 1] - pos[i]), slerp(quats[i], quats[i + 1], u)


def look_at_cam2world(eye_m, target_m, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """OpenCV camera-to-world (4x4) for a camera at ``eye_m`` looking at ``target_m``."""
    eye = np.asarray(eye_m, dtype=float)
    fwd = np.asarray(target_m, dtype=float) - eye
    n = np.linalg.norm(fwd)
    if n < 1e-9:
        raise ValueError("look-at target coincides with the camera position")
    fwd /= n
    up = np.asarray(up, dtype=float)
    right = np.cross(fwd, up)
    if np.linalg.norm(right) < 1e-6:  # looking straight up/down: pick north as image-up
        right = np.cross(fwd, np.array([0.0, 1.0, 0.0]))
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    t = np.eye(4)
    t[:3, 0], t[:3, 1], t[:3, 2], t[:3, 3] = right, down, fwd, eye
    return t


def cam2world_from_yaw_pitch(position_m, yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """OpenCV camera-to-world for a level-rolled camera with heading ``yaw_deg`` and ``pitch_deg``."""
    yaw, pitch = np.radians(yaw_deg), np.radians(pitch_deg)
    fwd = np.array([np.sin(yaw) * np.cos(pitch), np.cos(yaw) * np.cos(pitch), np.sin(pitch)])
    right = np.array([np.cos(yaw), -np.sin(yaw), 0.0])
    down = np.cross(fwd, right)
    t = np.eye(4)
    t[:3, 0], t[:3, 1], t[:3, 2], t[:3, 3] = right, down, fwd, np.asarray(position_m, dtype=float)
    return t


def yaw_pitch_from_cam2world(c2w) -> tuple[float, float]:
    """Heading and elevation (degrees) of an OpenCV camera's optical axis."""
    fwd = np.asarray(c2w, dtype=float)[:3, 2]
    yaw = float(np.degrees(np.arctan2(fwd[0], fwd[1])))
    pitch = float(np.degrees(np.arcsin(np.clip(fwd[2], -1.0, 1.0))))
    return yaw, pitch


def distort(x, y, dist) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV k1 k2 p1 p2 distortion of normalised image coordinates (z = 1): where a point at
    (x, y) through an ideal pinhole lands in the real image."""
    k1, k2, p1, p2 = dist
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2
    return (x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
            y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y)


def undistort(x, y, dist, iters: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of :func:`distort` (fixed-point iteration): normalised pinhole coordinates of
    distorted image points."""
    k1, k2, p1, p2 = dist
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    xu, yu = x.copy(), y.copy()
    for _ in range(iters):
        r2 = xu * xu + yu * yu
        radial = 1 + k1 * r2 + k2 * r2 * r2
        dx = 2 * p1 * xu * yu + p2 * (r2 + 2 * xu * xu)
        dy = p1 * (r2 + 2 * yu * yu) + 2 * p2 * xu * yu
        xu = (x - dx) / radial
        yu = (y - dy) / radial
    return xu, yu


def nearest_point_to_lines(origins, directions) -> np.ndarray:
    """The point with the least summed squared distance to the lines ``origins[i] + t *
    directions[i]`` (unit directions): where a set of cameras' optical axes meet."""
    a, b = np.zeros((3, 3)), np.zeros(3)
    for o, d in zip(np.asarray(origins, float), np.asarray(directions, float)):
        p = np.eye(3) - np.outer(d, d)
        a += p
        b += p @ o
    return np.linalg.lstsq(a, b, rcond=None)[0]
