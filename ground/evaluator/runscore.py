"""Scoring what a trained run renders, with that run's own training images as references.

Any run the engine trained scores the same way, the simulator's or a phone's: its model
renders each camera (at the evaluator's input width, so a 4K pose costs what a small one
does), the references are the images it was trained on, as its ``config.json`` says how it
loaded them, and the evaluator — the paper's CNN on the render alone, or the evidence model on
the render and its evidence maps (:mod:`.evidence`) — gives each render a probability.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .evidence import ReferenceViews, evidence_signals, model_input

__all__ = ["run_references", "dataset_references", "render_evidence", "score_inputs", "score_views"]


def run_references(model, body: dict, data: Path | None = None) -> ReferenceViews:
    """The references of a run (its model and ``config.json`` body): the training images of
    its dataset (``data``: the dataset's folder, where it is no longer where the run was
    trained from), their depth rendered by the model. Raises ValueError naming what differs."""
    from flynerf.ground.nerf.data import load_dataset

    root = Path(data if data is not None else body["dataset"])
    if not root.exists():
        raise ValueError(f"the run's dataset {root} is not there: pass the dataset's folder (--data DIR)")
    ds = load_dataset(root, **body.get("load", {}))
    train = ds.subset(ds.train_idx)
    if len(train.images) != body["n_images"]:
        raise ValueError(f"{root} has {len(train.images)} training images, the run was trained on {body['n_images']}: "
                         f"not the run's dataset")
    names = [Path(n).name for n in body.get("images") or []]  # by file name: a dataset moved may lay out anew
    mine = [Path(n).name for n in train.names]
    if names and mine and mine != names:
        first = next(i for i, (x, y) in enumerate(zip(mine, names)) if x != y)
        raise ValueError(f"{root}: training image {first} is {mine[first]!r}, the run's is {names[first]!r}: "
                         f"not the run's dataset")
    return ReferenceViews.from_model(model, train.cam2world, train.intrinsics, train.images)


def dataset_references(model, root: Path) -> ReferenceViews:
    """The references of a model trained on every image of the dataset at ``root`` (a
    mission's ``train/<arm>``)."""
    from flynerf.ground.nerf.data import load_dataset

    ds = load_dataset(root, holdout_every=0)
    return ReferenceViews.from_model(model, ds.cam2world, ds.intrinsics, ds.images)


def render_evidence(model, cams, refs: ReferenceViews | None, width: int, progress=None, coverage=None):
    """Render each camera (OpenCV camera-to-world, intrinsics) with ``model`` at ``width``:
    the renders (uint8), and with references each one's evidence stack and signals (its
    evidence summary, :meth:`~.evidence.Evidence.summary`, and its nearest training camera;
    with a :class:`~flynerf.ground.planner.coverage.ViewCoverage`, its ``view_coverage`` too)."""
    from flynerf.ground.nerf.render import render_view

    rgbs, stacks, signals = [], [], []
    for i, (c2w, k) in enumerate(cams):
        k = k.scaled(width / k.width)
        view = render_view(model, np.asarray(c2w, float), k)
        rgbs.append((np.clip(view.rgb, 0, 1) * 255 + 0.5).astype(np.uint8))
        if refs is not None:
            ev = refs.evidence(c2w, k, view.rgb, view.depth, view.acc)
            stacks.append(ev.stack())
            signals.append({**evidence_signals(ev, c2w, refs.coverage.cams),
                            **({"view_coverage": coverage.fraction(c2w, k, view.depth)} if coverage is not None else {})})
        if progress:
            progress(i + 1, len(cams))
    return rgbs, stacks, signals


def score_inputs(scorer, rgbs, stacks) -> np.ndarray:
    """The scorer's probabilities for renders (and, for an evidence model, their stacks)."""
    if scorer.needs_evidence and len(stacks) != len(rgbs):
        raise ValueError("this evaluator takes evidence maps: it needs the run's references")
    if not rgbs:
        return np.zeros(0)
    if len({im.shape for im in rgbs}) != 1:  # cameras of several aspect ratios: each scored alone
        return np.concatenate([_score(scorer, rgbs[i][None], stacks[i][None] if stacks else None)
                               for i in range(len(rgbs))])
    return _score(scorer, np.stack(rgbs), np.stack(stacks) if stacks else None)


def score_views(model, scorer, cams, refs: ReferenceViews | None = None, progress=None) -> tuple[np.ndarray, list[dict]]:
    """Render each camera with ``model`` at the scorer's input width and score it: the
    probabilities (N,) and, with references, each render's signals (see :func:`render_evidence`)."""
    if scorer.needs_evidence and refs is None:
        raise ValueError("this evaluator takes evidence maps: it needs the run's references")
    rgbs, stacks, signals = render_evidence(model, cams, refs, scorer.prep.size[1], progress)
    return score_inputs(scorer, rgbs, stacks), signals


def _score(scorer, rgb, stack) -> np.ndarray:
    return scorer.score(model_input(rgb, stack)) if scorer.needs_evidence else scorer.score(rgb)
