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

import dataclasses
from dataclasses import dataclass

import torch
from torch import nn

__all__ = ["EvaluatorConfig", "EvaluatorCNN", "EvidenceConfig", "EvidenceCNN", "EvidenceEnsemble", "evidence_network",
           "build", "calibrated_logits", "count_params"]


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


@dataclass(frozen=True)
class EvidenceConfig:
    """The evidence model: small, as its inputs already say where the render disagrees with
    the cameras; the network has to weigh that, not find it."""

    input_hw: tuple[int, int] = (96, 128)
    in_channels: int = 7  #: the render's RGB and the four evidence maps
    channels: tuple[int, int, int] = (16, 32, 64)
    fc: int = 32
    dropout: float = 0.2
    members: int = 1  #: networks of this shape whose logits are averaged (:class:`EvidenceEnsemble` when > 1)
    curves: int = 1  #: calibration curves whose probabilities are averaged (one a calibration fold's, when > 1)


def calibrated_logits(calibration: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """The logit of the mean of K calibrated probabilities, sigmoid(scale_k * z + bias_k), with
    ``calibration`` the K (scale, bias) pairs flat; for K = 1 Platt scaling, ``scale * z + bias``.
    The mean of the curves fitted on different held-out scenes is the calibration to expect on
    a scene none of them saw: surer where the curves agree, less sure where they part."""
    c = calibration.view(-1, 2)
    if c.shape[0] == 1:
        return c[0, 0] * z + c[0, 1]
    u = c[:, 0] * z[:, None] + c[:, 1]  # log mean sigmoid(u) - log mean sigmoid(-u): the 1/K cancels
    return torch.logsumexp(-nn.functional.softplus(-u), 1) - torch.logsumexp(-nn.functional.softplus(u), 1)


class EvidenceCNN(nn.Module):
    """(N, 7, H, W) render and evidence maps -> (N,) probability that the render is high quality.

    Three 3x3 convolutions with ReLU and 2x2 max-pooling; the last one's features pooled over
    the image both by mean and by maximum (a small bad region is as telling as a broad one),
    beside each input channel's mean; one hidden layer. The output passes a calibration
    (:func:`calibrated_logits`, fitted after training on scenes the network was not fitted
    on) before the sigmoid."""

    def __init__(self, cfg: EvidenceConfig = EvidenceConfig()):
        super().__init__()
        self.cfg = cfg
        layers, c_in = [], cfg.in_channels
        for c in cfg.channels:
            layers += [nn.Conv2d(c_in, c, 3, padding=1), nn.ReLU(inplace=True), nn.MaxPool2d(2)]
            c_in = c
        self.features = nn.Sequential(*layers)
        self.head = nn.Sequential(nn.Linear(2 * c_in + cfg.in_channels, cfg.fc), nn.ReLU(inplace=True),
                                  nn.Dropout(cfg.dropout), nn.Linear(cfg.fc, 1))
        self.register_buffer("calibration", torch.tensor([1.0, 0.0] * cfg.curves))

    def raw_logits(self, x: torch.Tensor) -> torch.Tensor:
        f = self.features(x)
        pooled = torch.cat([f.mean((2, 3)), f.amax((2, 3)), x.mean((2, 3))], 1)
        return self.head(pooled)[:, 0]

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        return calibrated_logits(self.calibration, self.raw_logits(x))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.logits(x))


class EvidenceEnsemble(nn.Module):
    """``cfg.members`` evidence networks, each fitted from its own seed, as one model: the mean
    of their raw logits, then one calibration, as :class:`EvidenceCNN` has. Networks that agree
    on the training scenes disagree where a scene is new, and their mean is the less sure
    there; one ONNX file scores them all."""

    def __init__(self, cfg: EvidenceConfig):
        super().__init__()
        if cfg.members < 2:
            raise ValueError(f"an ensemble needs at least 2 members, got {cfg.members}")
        self.cfg = cfg
        one = dataclasses.replace(cfg, members=1, curves=1)
        self.members = nn.ModuleList(EvidenceCNN(one) for _ in range(cfg.members))
        self.register_buffer("calibration", torch.tensor([1.0, 0.0] * cfg.curves))

    @classmethod
    def of(cls, nets: list[EvidenceCNN]) -> "EvidenceEnsemble":
        """The ensemble of fitted ``nets`` (their own calibrations set aside)."""
        ens = cls(dataclasses.replace(nets[0].cfg, members=len(nets), curves=1))
        for mine, net in zip(ens.members, nets):
            mine.calibration = torch.tensor([1.0, 0.0])
            mine.load_state_dict({**net.state_dict(), "calibration": mine.calibration})
        return ens.eval()

    def raw_logits(self, x: torch.Tensor) -> torch.Tensor:
        return torch.stack([m.raw_logits(x) for m in self.members]).mean(0)

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        return calibrated_logits(self.calibration, self.raw_logits(x))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.logits(x))


def evidence_network(cfg: EvidenceConfig) -> nn.Module:
    """One :class:`EvidenceCNN`, or an :class:`EvidenceEnsemble` where ``cfg.members`` > 1."""
    return EvidenceEnsemble(cfg) if cfg.members > 1 else EvidenceCNN(cfg)


def build(kind: str, body: dict) -> nn.Module:
    """A network of ``kind`` ("paper" or "evidence") from its config's fields (as a trained
    model's ``config.json`` records them)."""
    if kind == "paper":
        return EvaluatorCNN(EvaluatorConfig(tuple(body["input_hw"]), tuple(body["channels"]), tuple(body["fc"]),
                                            body["dropout"]))
    if kind == "evidence":
        return evidence_network(EvidenceConfig(tuple(body["input_hw"]), body["in_channels"], tuple(body["channels"]),
                                               body["fc"], body["dropout"], body.get("members", 1),
                                               body.get("curves", 1)))
    raise ValueError(f"unknown evaluator kind {kind!r}: paper or evidence")


def count_params(m: nn.Module) -> int:
    return sum(p.numel() for p in m.parameters())
