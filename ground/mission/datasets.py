"""The mission's training sets: ingested flights (and extra folders of frames) as one
nerfstudio ``transforms.json`` with the region of interest, in a folder of its own: its images
are hard links to the sources' (copies where links cannot be made), so that the dataset names
no path outside itself, as :func:`~flynerf.ground.nerf.data.load_dataset` requires."""

from __future__ import annotations

import json
import os
import shutil
from collections import Counter
from pathlib import Path

import numpy as np
from PIL import Image

from flynerf.ground.inputfilter import filter_frames
from flynerf.shared.files import write_json

__all__ = ["flight_folder", "captured_positions", "training_set"]

#: per-image camera keys a flight's transforms.json may give once at its top
_CAMERA_KEYS = ("fl_x", "fl_y", "cx", "cy", "w", "h", "camera_model", "k1", "k2", "p1", "p2")


def flight_folder(out: Path, drone_id: str, flight: str) -> Path:
    """Where ingest writes a flight's dataset in mission folder ``out``."""
    return Path(out) / "data" / drone_id / flight


def captured_positions(out: Path, drone_id: str, flights: list[str]) -> np.ndarray:
    """(M, 3) world positions of the cameras of ingested ``flights`` (missing flights: none)."""
    pos = []
    for f in flights:
        p = flight_folder(out, drone_id, f) / "transforms.json"
        if p.is_file():
            pos += [np.array(fr["transform_matrix"])[:3, 3] for fr in json.loads(p.read_text())["frames"]]
    return np.array(pos).reshape(-1, 3)


def _link(src: Path, dst: Path) -> None:
    """``dst`` the same file as ``src`` (a hard link, else a copy); one already there is kept
    (a source image is written once, atomically, and never changes)."""
    if dst.exists():
        return
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(dst.name + ".part")
    tmp.unlink(missing_ok=True)
    try:
        os.link(src, tmp)
    except OSError:
        shutil.copyfile(src, tmp)
    os.replace(tmp, dst)


def training_set(out: Path, name: str, sources: list[Path], roi=None, input_filter: bool = True) -> tuple[Path, Counter]:
    """``out/train/<name>/transforms.json`` over the dataset folders ``sources``, each frame
    carrying its own camera, with ``scene_bounds`` = ``roi`` (two corners) when given; with
    ``input_filter`` blurred / badly exposed frames are left out, each judged against its own
    folder and the whole set. Returns the folder and the rejected frames' reasons, counted."""
    out = Path(out)
    root = out / "train" / name
    root.mkdir(parents=True, exist_ok=True)
    rejected = Counter()
    bodies = [json.loads((src / "transforms.json").read_text()) for src in sources]
    items = [(src, body, f) for src, body in zip(sources, bodies) for f in body["frames"]]
    keep = [True] * len(items)
    if input_filter:
        keep, why = filter_frames([np.asarray(Image.open(src / f["file_path"]).convert("RGB")) for src, _, f in items],
                                  groups=[str(src) for src, _, _ in items])
        rejected.update(w for w in why if w)
    frames = []
    for (src, body, f), kept in zip(items, keep):
        if not kept:
            continue
        f = dict(f)
        rel = Path("src") / src.relative_to(out) / f["file_path"]  # the same name in every set: warm starts match by it
        _link(src / f["file_path"], root / rel)
        f["file_path"] = rel.as_posix()
        for k in _CAMERA_KEYS:
            if k in body and k not in f:
                f[k] = body[k]
        frames.append(f)
    top = next((t for t in ({k: v for k, v in b.items() if k != "frames"} for b in bodies) if t), {})
    body = {**top, "frames": frames}
    for k in _CAMERA_KEYS:
        if k != "camera_model":
            body.pop(k, None)
    if roi is not None:
        body["scene_bounds"] = roi
    write_json(root / "transforms.json", body)
    return root, rejected
