"""ONNX export (one self-contained file, dynamic batch, preprocessing in its metadata) and
scoring with onnxruntime only.

The export uses torch's TorchScript-based exporter (``dynamo=False``): it writes weights inside
the file and needs no onnxscript; torch marks it deprecated, so moving to the torch.export-based
exporter (with ``external_data=False``) is the way forward once onnxscript is a dependency."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .preprocess import Preprocess

__all__ = ["export_onnx", "flush_subnormals", "Scorer", "METADATA_KEY", "default_model_path", "model_path"]

METADATA_KEY = "flynerf.preprocess"


def flush_subnormals(model) -> int:
    """Set every weight smaller than float32's smallest normal number to zero, in place; returns
    how many. Weight decay leaves the weights of units that stopped learning at subnormal values
    (a model trained with ``--weight-decay 1e-4`` had 1.2M of its 3.2M there); a CPU multiplies
    those tens of times slower, and onnxruntime scored such a model at 54 renders/s instead of
    390. They are worth less than 1e-38 each: the outputs do not change."""
    import torch

    n = 0
    with torch.no_grad():
        for t in model.parameters():
            tiny = (t != 0) & (t.abs() < torch.finfo(t.dtype).tiny)
            n += int(tiny.sum())
            t[tiny] = 0.0
    return n


def export_onnx(model, prep: Preprocess, path: Path, check: bool = True, atol: float = 1e-4) -> Path:
    """Write ``model`` to ``path`` (its subnormal weights flushed to zero first, see
    :func:`flush_subnormals`); with ``check``, torch and onnxruntime must agree to ``atol``."""
    import onnx
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model = model.eval()
    flush_subnormals(model)
    h, w = prep.size
    dummy = torch.zeros(2, prep.channels, h, w)
    torch.onnx.export(model, (dummy,), str(path), input_names=["image"], output_names=["prob"],
                      dynamic_axes={"image": {0: "batch"}, "prob": {0: "batch"}}, dynamo=False)
    m = onnx.load(str(path))
    entry = m.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, prep.to_json()
    onnx.save(m, str(path))
    if check:
        x = torch.from_numpy(np.random.default_rng(0).normal(size=(5, prep.channels, h, w)).astype(np.float32))
        with torch.no_grad():
            ref = model(x).numpy()
        got = Scorer(path).session.run(None, {"image": x.numpy()})[0]
        err = float(np.abs(ref - got).max())
        if err > atol:
            raise RuntimeError(f"ONNX export disagrees with torch by {err:.2e} (> {atol})")
    return path


class Scorer:
    """Scores batches of renders with an exported evaluator (onnxruntime, CPU)."""

    def __init__(self, path: str | Path, threads: int | None = None):
        import onnxruntime as ort

        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"evaluator model {path} does not exist")
        opts = ort.SessionOptions()
        if threads:
            opts.intra_op_num_threads = threads
        self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        meta = self.session.get_modelmeta().custom_metadata_map
        if METADATA_KEY not in meta:
            raise ValueError(f"{path} has no {METADATA_KEY!r} metadata: not a FlyNeRF evaluator")
        self.prep = Preprocess.from_json(meta[METADATA_KEY])
        card = path.parent / "model.json"  # its model card, where it was shipped with one
        self.card = json.loads(card.read_text()) if card.is_file() else {}

    @property
    def recipe(self) -> dict | None:
        """The recipe of the NeRFs whose renders it learned from, as dotted paths of a
        ``TrainConfig`` (its card's ``nerf``; None: mixed, or no card says)."""
        return self.card.get("nerf")

    @property
    def needs_evidence(self) -> bool:
        """True for a model that takes the evidence maps beside the render (see :mod:`.evidence`)."""
        return self.prep.needs_evidence

    def score(self, images, batch_size: int = 64) -> np.ndarray:
        """Probabilities (N,) that each image (N, H, W, 3; uint8 or float in [0, 1]) is high
        quality; for an evidence model, each input (N, H, W, 7) of
        :func:`~flynerf.ground.evaluator.evidence.model_input`."""
        x = self.prep(images)
        out = [self.session.run(None, {"image": x[i : i + batch_size]})[0] for i in range(0, len(x), batch_size)]
        return np.concatenate(out).reshape(-1)


def default_model_path() -> Path:
    """The evaluator shipped in the package (see ``models/MODEL_CARD.md``)."""
    p = Path(__file__).parent / "models" / "evaluator.onnx"
    if not p.is_file():
        raise FileNotFoundError(f"no shipped evaluator at {p}: train and export one "
                                "('flynerf evaluator dataset|train|export') and pass --evaluator")
    return p


def model_path(kind: str | None = None) -> Path:
    """The package's evaluator of ``kind`` ("paper" or "evidence"; None: the shipped default,
    ``models/evaluator.onnx``); the others live in ``models/<kind>/``. A path that may not
    exist, for a kind the package does not ship."""
    if kind is None:
        return default_model_path()
    root = Path(__file__).parent / "models"
    p = root / kind / "evaluator.onnx"
    card = root / "model.json"
    if not p.is_file() and card.is_file() and json.loads(card.read_text()).get("kind", "paper") == kind:
        return root / "evaluator.onnx"
    return p
