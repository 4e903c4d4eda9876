"""The datasets ingest writes are what nerfstudio's dataparser reads."""

import json

import numpy as np
import pytest

from flynerf.ground.ingest.dataset import FlightDataset, write_merged
from flynerf.shared import geometry
from flynerf.shared.codec import encode_jpeg
from flynerf.shared.messages import Frame, Intrinsics

NERFSTUDIO_CAMERA_MODELS = {"SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV", "OPENCV_FISHEYE"}


def frame(seq, flight="f1", eye=(5.0, 0.0, 2.0), dist=None, fx=40.0):
    c2w = geometry.look_at_cam2world(eye, [0, 0, 0])
    p, q = geometry.pose_from_matrix(c2w)
    img = encode_jpeg(np.full((30, 40, 3), seq % 255, np.uint8))
    return Frame("d1", flight, seq, 1.0 + seq, tuple(p), tuple(q), Intrinsics(40, 30, fx, fx, 20.0, 15.0, dist), img)


def read_like_nerfstudio(path):
    """The fields and conventions nerfstudio's ``nerfstudio_dataparser`` relies on."""
    meta = json.loads(path.read_text())
    assert meta.get("camera_model", "OPENCV") in NERFSTUDIO_CAMERA_MODELS
    out = []
    for f in meta["frames"]:
        img = path.parent / f["file_path"]
        assert img.is_file(), img
        c2w = np.array(f["transform_matrix"])
        assert c2w.shape == (4, 4)
        intr = {k: f.get(k, meta.get(k)) for k in ("fl_x", "fl_y", "cx", "cy", "w", "h")}
        assert all(v is not None for v in intr.values()), intr
        out.append((img, c2w, intr))
    return out


def test_transforms_json_fields_and_convention(tmp_path):
    ds = FlightDataset(tmp_path, "d1", "f1")
    f = frame(0)
    assert ds.add(f)
    assert not ds.add(f)  # duplicate
    ds.write_transforms()
    [(img, c2w_gl, intr)] = read_like_nerfstudio(tmp_path / "d1" / "f1" / "transforms.json")
    assert img.read_bytes() == f.image
    # OpenGL camera: looks down -z, toward the origin from (5, 0, 2)
    forward = -c2w_gl[:3, 2]
    assert np.allclose(forward, -np.array([5, 0, 2]) / np.linalg.norm([5, 0, 2]))
    assert np.allclose(c2w_gl[:3, 3], [5, 0, 2])
    assert intr == {"fl_x": 40.0, "fl_y": 40.0, "cx": 20.0, "cy": 15.0, "w": 40, "h": 30}


def test_resume_and_merge(tmp_path):
    ds = FlightDataset(tmp_path, "d1", "f1")
    for i in range(3):
        ds.add(frame(i))
    ds2 = FlightDataset(tmp_path, "d1", "f1")  # a restarted ingest
    assert ds2.seqs() == [0, 1, 2]
    assert not ds2.add(frame(1))
    other = FlightDataset(tmp_path, "d1", "f2")
    other.add(frame(0, flight="f2", dist=(0.1, 0.0, 0.0, 0.0), fx=50.0))
    write_merged(tmp_path, [ds2, other])
    entries = read_like_nerfstudio(tmp_path / "transforms.json")
    assert len(entries) == 4
    merged = json.loads((tmp_path / "transforms.json").read_text())
    # intrinsics differ between the flights, so they are per frame
    assert "fl_x" not in merged and merged["frames"][3]["fl_x"] == 50.0
    assert merged["frames"][3]["camera_model"] == "OPENCV" and merged["frames"][3]["k1"] == 0.1


def test_wrong_flight_refused(tmp_path):
    with pytest.raises(ValueError):
        FlightDataset(tmp_path, "d1", "f1").add(frame(0, flight="f2"))
