"""Training the evaluator CNN: binary cross-entropy, Adam, seeded (20 epochs, as the paper)."""

from __future__ import annotations

import numpy as np
import torch

from .model import EvaluatorCNN, EvaluatorConfig
from .preprocess import Preprocess

__all__ = ["train_evaluator", "fit_calibration", "raw_logits", "set_calibration"]


def _jitter(xb: torch.Tensor, gen: torch.Generator, prep: Preprocess, colour: float, shift: int) -> torch.Tensor:
    """Label-preserving changes of a normalised batch: each image's brightness and contrast
    scaled by up to ``colour`` (a dimmer or brighter scene is not a better or worse
    reconstruction) and the image moved by up to ``shift`` pixels, edges repeated (the same
    render from a slightly turned camera)."""
    n = len(xb)
    if colour > 0:
        mean = torch.tensor(prep.mean[:3], dtype=xb.dtype).view(1, 3, 1, 1)
        std = torch.tensor(prep.std[:3], dtype=xb.dtype).view(1, 3, 1, 1)
        rgb = xb[:, :3] * std + mean
        gain = 1 + colour * (2 * torch.rand(n, 1, 1, 1, generator=gen) - 1)
        contrast = 1 + colour * (2 * torch.rand(n, 1, 1, 1, generator=gen) - 1)
        mu = rgb.mean((1, 2, 3), keepdim=True)
        rgb = ((rgb - mu) * contrast + mu) * gain
        xb = torch.cat([(rgb.clamp(0, 1) - mean) / std, xb[:, 3:]], 1)
    if shift > 0:
        h, w = xb.shape[-2:]
        padded = torch.nn.functional.pad(xb, (shift, shift, shift, shift), mode="replicate")
        dx, dy = (torch.randint(0, 2 * shift + 1, (2, n), generator=gen)).tolist()
        xb = torch.stack([padded[i, :, dy[i] : dy[i] + h, dx[i] : dx[i] + w] for i in range(n)])
    return xb


def train_evaluator(images, labels, cfg: EvaluatorConfig = EvaluatorConfig(), prep: Preprocess | None = None,
                    epochs: int = 20, batch_size: int = 32, lr: float = 1e-3, seed: int = 0, log=None,
                    flip: bool = True, colour_jitter: float = 0.0, shift_px: int = 0, weight_decay: float = 0.0,
                    model: torch.nn.Module | None = None):
    """Fit a CNN to ``images`` (N, H, W, 3) and 0/1 ``labels`` (or soft targets in [0, 1], as
    :func:`~flynerf.ground.evaluator.labels.soft_label` gives); returns (model, per-epoch losses).
    ``flip``: mirror a random half of every batch left-right (a mirrored render is as good or
    as bad as the render; measured to generalise better to unseen scenes). ``colour_jitter``
    and ``shift_px``: see :func:`_jitter` (off by default); ``weight_decay``: Adam's L2
    penalty. ``model``: another network to fit (the evidence model; ``images`` then holds its
    inputs, as ``prep`` reads them) instead of the paper's CNN of ``cfg``."""
    prep = prep or Preprocess(size=cfg.input_hw)
    y = np.asarray(labels, dtype=np.float32)
    if not np.all((y >= 0) & (y <= 1)):
        raise ValueError("labels must be 0 (low quality) or 1 (high quality), or soft targets between them")
    x = torch.from_numpy(prep(images))
    y = torch.from_numpy(y)
    if len(x) != len(y):
        raise ValueError(f"{len(x)} images but {len(y)} labels")
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    model = EvaluatorCNN(cfg) if model is None else model
    opt = torch.optim.Adam(model.parameters(), lr=lr, weight_decay=weight_decay)
    loss_fn = torch.nn.BCEWithLogitsLoss()
    losses = []
    for epoch in range(epochs):
        model.train()
        order = torch.randperm(len(x), generator=gen)
        total = 0.0
        for i in range(0, len(x), batch_size):
            idx = order[i : i + batch_size]
            xb = x[idx]
            if flip:
                m = torch.rand(len(idx), generator=gen) < 0.5
                xb = torch.where(m[:, None, None, None], xb.flip(-1), xb)
            if colour_jitter > 0 or shift_px > 0:
                xb = _jitter(xb, gen, prep, colour_jitter, shift_px)
            loss = loss_fn(model.logits(xb), y[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        losses.append(total / len(x))
        if log is not None:
            log(f"epoch {epoch + 1}/{epochs} loss {losses[-1]:.4f}")
    return model.eval(), losses


def raw_logits(model, x: np.ndarray) -> np.ndarray:
    """The model's logits before its calibration, for preprocessed inputs ``x``."""
    model.eval()
    with torch.no_grad():
        return torch.cat([model.raw_logits(torch.from_numpy(x[i : i + 256])) for i in range(0, len(x), 256)]).numpy()


def set_calibration(model, logits: np.ndarray, labels, groups=None) -> list[tuple[float, float]]:
    """Platt scaling of raw ``logits`` (of renders the network that made them was not fitted
    on) to ``labels``: one (scale, bias), or with ``groups`` (each render's calibration fold)
    one a group, their probabilities averaged (:func:`~flynerf.ground.evaluator.model.calibrated_logits`).
    Set in the model's ``calibration`` buffer and returned."""
    from .labels import platt_curves

    curves = platt_curves(logits, labels, groups)
    flat = torch.tensor([c for ab in curves for c in ab], dtype=model.calibration.dtype)
    if flat.shape != model.calibration.shape:
        raise ValueError(f"{len(curves)} calibration curves for a model built for {model.calibration.numel() // 2}")
    with torch.no_grad():
        model.calibration.copy_(flat)
    return curves


def fit_calibration(model, x: np.ndarray, labels) -> tuple[float, float]:
    """Platt scaling: the (scale, bias) of the model's logits that best predict ``labels`` on
    preprocessed inputs ``x`` (renders the network was not fitted on), set in the model's
    ``calibration`` buffer and returned."""
    return set_calibration(model, raw_logits(model, x), labels)[0]
