import json

import numpy as np

from flynerf.onboard.camera import ReplayCamera, SyntheticCamera, iterate
from flynerf.shared import geometry
from flynerf.shared.codec import encode_jpeg


def test_synthetic_camera():
    cam = SyntheticCamera(64, 48, n_frames=3)
    imgs = list(iterate(cam))
    assert len(imgs) == 3
    assert imgs[0].rgb.shape == (48, 64, 3)
    assert imgs[0].rgb.std() > 20  # real texture, not flat colour
    geometry.check_rotation(imgs[1].cam2world[:3, :3])


def test_replay_nerfstudio_dataset(tmp_path):
    (tmp_path / "images").mkdir()
    c2w_cv = geometry.look_at_cam2world([3, 0, 2], [0, 0, 0])
    jpeg = encode_jpeg(np.full((20, 30, 3), 128, np.uint8))
    (tmp_path / "images" / "a.jpg").write_bytes(jpeg)
    body = {"fl_x": 25.0, "fl_y": 25.0, "cx": 15.0, "cy": 10.0, "w": 30, "h": 20, "k1": 0.01,
            "frames": [{"file_path": "images/a.jpg",
                        "transform_matrix": geometry.opengl_from_opencv_c2w(c2w_cv).tolist()}]}
    (tmp_path / "transforms.json").write_text(json.dumps(body))
    cam = ReplayCamera(tmp_path)
    img = cam.read()
    assert img.jpeg == jpeg  # passes through byte-for-byte
    assert np.allclose(img.cam2world, c2w_cv)
    assert img.intrinsics.distortion == (0.01, 0.0, 0.0, 0.0)
    assert cam.read() is None


def test_depth_aligned_to_colour_moves_by_the_baseline():
    from flynerf.onboard.camera.realsense import align_depth_to_colour
    from flynerf.shared.messages import Intrinsics

    intr = Intrinsics(80, 60, 60.0, 60.0, 40.0, 30.0)
    depth = np.full((60, 80), 2.0, np.float32)
    depth[20:40, 30:50] = 1.0  # a box in front of a wall
    d2c = np.eye(4)
    d2c[0, 3] = -0.05  # the colour camera 5 cm to the depth camera's right: points move left
    out = align_depth_to_colour(depth, intr, intr, d2c)
    # at 1 m, 60 px * 0.05 m / 1 m = 3 px; at 2 m, 1.5 px
    row = out[30]
    assert np.all(row[27:47] == 1.0) and row[26] == 2.0 and np.all(row[48:78] == 2.0)
    assert row[47] == 0  # wall the colour camera sees past the box's edge, hidden from the depth camera
    assert np.all(row[:26] == 2.0) and np.all(out[:, -1] == 0)  # no holes; nothing lands past the view's edge
    assert np.array_equal(align_depth_to_colour(depth, intr, intr, np.eye(4)), depth)
