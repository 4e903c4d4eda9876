import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flynerf.shared import geometry as g

finite = st.floats(-1e3, 1e3, allow_nan=False)
vec3 = st.tuples(finite, finite, finite)
quat = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 4).filter(lambda q: np.linalg.norm(q) > 0.1)


def unit(q):
    q = np.asarray(q, float)
    return q / np.linalg.norm(q)


@given(quat)
def test_quat_matrix_round_trip(q):
    q = unit(q)
    q2 = g.quat_from_matrix(g.matrix_from_quat(q))
    assert min(np.abs(q - q2).max(), np.abs(q + q2).max()) < 1e-7


@given(quat)
def test_matrix_is_rotation(q):
    r = g.matrix_from_quat(unit(q))
    g.check_rotation(r)


@given(vec3)
def test_ned_world_round_trip(v):
    assert np.allclose(g.ned_from_world(g.world_from_ned(v)), v)


def test_ned_axes():
    # north in NED (1,0,0) is +y in ENU; down (0,0,1) is -z
    assert np.allclose(g.world_from_ned([1, 0, 0]), [0, 1, 0])
    assert np.allclose(g.world_from_ned([0, 1, 0]), [1, 0, 0])
    assert np.allclose(g.world_from_ned([0, 0, 1]), [0, 0, -1])


@given(quat, vec3)
def test_opencv_opengl_round_trip(q, t):
    c2w = g.pose_matrix(t, unit(q))
    assert np.allclose(g.opencv_from_opengl_c2w(g.opengl_from_opencv_c2w(c2w)), c2w)


def test_opengl_camera_looks_down_minus_z():
    c2w_cv = g.look_at_cam2world([0, -5, 0], [0, 0, 0])  # looking north
    gl = g.opengl_from_opencv_c2w(c2w_cv)
    assert np.allclose(-gl[:3, 2], [0, 1, 0])  # OpenGL forward is -z
    assert np.allclose(gl[:3, 1], [0, 0, 1])  # OpenGL up is +y = world up


def test_look_at_axes():
    c2w = g.look_at_cam2world([0, -5, 2], [0, 0, 2])
    assert np.allclose(c2w[:3, 2], [0, 1, 0])  # forward north
    assert np.allclose(c2w[:3, 0], [1, 0, 0])  # image right east
    assert np.allclose(c2w[:3, 1], [0, 0, -1])  # image down is world down


@given(st.floats(-180, 180), st.floats(-89, 89), vec3)
def test_yaw_pitch_round_trip(yaw, pitch, p):
    c2w = g.cam2world_from_yaw_pitch(p, yaw, pitch)
    g.check_rotation(c2w[:3, :3])
    y2, p2 = g.yaw_pitch_from_cam2world(c2w)
    assert abs(((y2 - yaw) + 180) % 360 - 180) < 1e-6
    assert abs(p2 - pitch) < 1e-6


@settings(max_examples=50)
@given(quat, quat, st.floats(0, 1))
def test_interpolate_pose_endpoints_and_unit(q0, q1, u):
    q0, q1 = unit(q0), unit(q1)
    times = [10.0, 12.0]
    pos = [[0, 0, 0], [2, 4, 6]]
    p, q = g.interpolate_pose(times, pos, [q0, q1], 10.0 + 2 * u)
    assert np.allclose(p, np.array([2, 4, 6]) * u)
    assert abs(np.linalg.norm(q) - 1) < 1e-9
    p0, qa = g.interpolate_pose(times, pos, [q0, q1], 10.0)
    assert min(np.abs(qa - q0).max(), np.abs(qa + q0).max()) < 1e-9


def test_slerp_midpoint():
    # halfway between identity and 90 deg about z is 45 deg about z
    q90 = [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)]
    q = g.slerp([1, 0, 0, 0], q90, 0.5)
    assert np.allclose(q, [np.cos(np.pi / 8), 0, 0, np.sin(np.pi / 8)])


@pytest.mark.parametrize("bad", [[1, 0, 0], [2, 0, 0, 0], [np.nan, 0, 0, 1]])
def test_check_quaternion_rejects(bad):
    with pytest.raises(ValueError):
        g.check_quaternion(bad)


def test_frame_to_world_offsets_and_turns():
    from flynerf.shared.geometry import frame_to_world

    t = frame_to_world(3.0, -2.0, 0.5, 90.0)
    assert np.allclose(t @ [1.0, 0.0, 0.0, 1.0], [3.0, -1.0, 0.5, 1.0])  # the frame's x is the world's y


def test_origin_from_a_fix_inverts_ned_to_global():
    from flynerf.shared.geodesy import ned_to_global, origin_from_fix

    origin = (-33.8568, 151.2153, 12.0)
    for ned in [(0.0, 0.0, 0.0), (350.0, -1200.0, -40.0), (-80.0, 45.0, 3.0)]:
        fix = ned_to_global(*ned, *origin)
        got = origin_from_fix(*ned, *fix)
        assert abs(got[0] - origin[0]) < 1e-9 and abs(got[1] - origin[1]) < 1e-9 and abs(got[2] - origin[2]) < 1e-9
