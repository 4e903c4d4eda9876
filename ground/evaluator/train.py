"""Training the evaluator CNN: binary cross-entropy, Adam, seeded (20 epochs, as the paper)."""

from __future__ import annotations

import numpy as np
import torch

from .model import EvaluatorCNN, EvaluatorConfig
from .preprocess import Preprocess

__all__ = ["train_evaluator"]


def train_evaluator(images, labels, cfg: EvaluatorConfig = EvaluatorConfig(), prep: Preprocess | None = None,
                    epochs: int = 20, batch_size: int = 32, lr: float = 1e-3, seed: int = 0, log=None,
                    flip: bool = True):
    """Fit a CNN to ``images`` (N, H, W, 3) and 0/1 ``labels``; returns (model, per-epoch losses).
    ``flip``: mirror a random half of every batch left-right (a mirrored render is as good or
    as bad as the render; measured to generalise better to unseen scenes)."""
    prep = prep or Preprocess(size=cfg.input_hw)
    y = np.asarray(labels, dtype=np.float32)
    if set(np.unique(y)) - {0.0, 1.0}:
        raise ValueError("labels must be 0 (low quality) or 1 (high quality)")
    x = torch.from_numpy(prep(images))
    y = torch.from_numpy(y)
    if len(x) != len(y):
        raise ValueError(f"{len(x)} images but {len(y)} labels")
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    model = EvaluatorCNN(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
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
            loss = loss_fn(model.logits(xb), y[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        losses.append(total / len(x))
        if log is not None:
            log(f"epoch {epoch + 1}/{epochs} loss {losses[-1]:.4f}")
    return model.eval(), losses
