"""The image evaluation CNN, as the paper describes it.

Three 3x3 convolutions (32, 64, 128 channels), each with ReLU and 2x2 max-pooling; flatten;
two fully connected layers, each with ReLU and dropout 0.5; a final linear layer with a
sigmoid; trained with binary cross-entropy. Input size and FC widths are configurable: the
paper's 16.3M parameters come out at a 128x128 input with a first FC layer of 496 units
(``EvaluatorConfig.paper()``); the default sees 96x128 (the 4:3 renders it is trained on, so
scoring them needs no resize) with a narrower first FC layer (128 units, 3.2M parameters), so
the shipped ONNX file stays small and scoring fast.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

__all__ = ["EvaluatorConfig", "EvaluatorCNN", "count_params"]


@dataclass(frozen=True)
class EvaluatorConfig:
    input_hw: tuple[int, int] = (96, 128)  #: (H, W): the 4:3 renders it is trained on, unresized
    channels: tuple[int, int, int] = (32, 64, 128)
    fc: tuple[int, int] = (128, 64)
    dropout: float = 0.5

    @classmethod
    def paper(cls) -> "EvaluatorConfig":
        return cls(input_hw=(128, 128), fc=(496, 64))


class EvaluatorCNN(nn.Module):
    """(N, 3, H, W) normalised images -> (N,) probability that the render is high quality."""

    def __init__(self, cfg: EvaluatorConfig = EvaluatorConfig()):
        super().__init__()
        self.cfg = cfg
        layers, c_in = [], 3
        for c in cfg.channels:
            layers += [nn.Conv2d(c_in, c, 3, padding=1), nn.ReLU(inplace=True), nn.MaxPool2d(2)]
            c_in = c
        self.features = nn.Sequential(*layers)
        h, w = cfg.input_hw
        flat = c_in * (h // 8) * (w // 8)
        self.head = nn.Sequential(
            nn.Flatten(),
            nn.Linear(flat, cfg.fc[0]), nn.ReLU(inplace=True), nn.Dropout(cfg.dropout),
            nn.Linear(cfg.fc[0], cfg.fc[1]), nn.ReLU(inplace=True), nn.Dropout(cfg.dropout),
            nn.Linear(cfg.fc[1], 1),
        )

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))[:, 0]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.logits(x))


def count_params(m: nn.Module) -> int:
    return sum(p.numel() for p in m.parameters())
