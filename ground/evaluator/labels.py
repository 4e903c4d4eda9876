"""The paper's quality label for a render with ground truth.

A render is *low quality* (0) when SSIM < 0.7 **and** PSNR < 20 dB, *high quality* (1)
otherwise. The paper's text ("an SSIM threshold of less than 0.7 and a PSNR value below 20")
can be read with "or"; its Table I settles it: a render at 17.0 dB / SSIM 0.73 is scored high,
which only the "and" reading allows. Both thresholds are configurable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["LabelRule", "label", "label_ceiling", "platt", "platt_curves", "platt_curves_prob", "roc_auc", "soft_label"]


@dataclass(frozen=True)
class LabelRule:
    psnr_db: float = 20.0
    ssim: float = 0.7

    def __call__(self, psnr_db: float, ssim: float) -> int:
        return 0 if (ssim < self.ssim and psnr_db < self.psnr_db) else 1


def label(psnr_db: float, ssim: float, rule: LabelRule = LabelRule()) -> int:
    return rule(psnr_db, ssim)


def soft_label(psnr_db, ssim, sigma_db: float, sigma_ssim: float, rule: LabelRule = LabelRule()) -> np.ndarray:
    """The chance that a render is high quality under ``rule`` if its PSNR and SSIM were known
    up to ``sigma_db`` and ``sigma_ssim``: the logistic of the larger margin over the rule's
    thresholds, each in its own sigmas (the score :func:`label_ceiling` ranks by). A target
    that orders renders within a class too, and says near the thresholds what the label cannot:
    that a 19.9 dB render is hardly worse than a 20.1 dB one."""
    from scipy.special import expit

    if not (sigma_db > 0 and sigma_ssim > 0):
        raise ValueError(f"soft labels need positive sigmas, got sigma_db={sigma_db}, sigma_ssim={sigma_ssim}")
    p, s = np.asarray(psnr_db, float), np.asarray(ssim, float)
    return expit(np.maximum((p - rule.psnr_db) / sigma_db, (s - rule.ssim) / sigma_ssim))


def roc_auc(score, y) -> float:
    """ROC AUC of ``score`` for the labels ``y`` (1 high, 0 low), by the Mann-Whitney rank sum
    (ties share their rank); NaN when ``y`` holds one class only."""
    from scipy.stats import rankdata

    score, y = np.asarray(score, float), np.asarray(y)
    pos, neg = y == 1, y == 0
    if not (pos.any() and neg.any()):
        return float("nan")
    r = rankdata(score)
    return float((r[pos].sum() - pos.sum() * (pos.sum() + 1) / 2) / (pos.sum() * neg.sum()))


def platt(x, y) -> tuple[float, float]:
    """Platt scaling: the (a, b) of the logistic P(high) = sigmoid(a x + b) that best fits the
    scores ``x`` to the 0/1 labels ``y`` (maximum likelihood, fitted on standardised scores)."""
    from scipy.optimize import minimize

    x, y = np.asarray(x, float), np.asarray(y, float)
    mu, sd = float(np.mean(x)), float(np.std(x)) or 1.0
    z = (x - mu) / sd

    def nll(ab):
        t = ab[0] * z + ab[1]
        return float(np.sum(np.logaddexp(0, t) - y * t))

    a, b = minimize(nll, np.array([1.0, 0.0]), method="Nelder-Mead").x
    return float(a / sd), float(b - a * mu / sd)


def platt_curves(x, y, groups=None) -> list[tuple[float, float]]:
    """Platt curves of the scores ``x`` to the 0/1 labels ``y``: one, or with ``groups`` one a
    group, in the order the groups first appear; a group of one class is refused (ValueError)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if groups is None:
        return [platt(x, y)]
    groups, curves = np.asarray(groups), []
    for g in dict.fromkeys(groups.tolist()):
        yg = y[groups == g]
        if yg.min() == yg.max():
            raise ValueError(f"calibration group {g} holds only {'high' if yg[0] else 'low'} renders ({len(yg)}): "
                             "a curve cannot be fitted to one class")
        curves.append(platt(x[groups == g], yg))
    return curves


def platt_curves_prob(curves, x) -> np.ndarray:
    """The mean over ``curves`` of sigmoid(scale * x + bias): what a model calibrated with them
    scores (:func:`~flynerf.ground.evaluator.model.calibrated_logits`)."""
    from scipy.special import expit

    return np.mean([expit(a * np.asarray(x, float) + b) for a, b in curves], 0)


def label_ceiling(psnr_db, ssim, sigma_db: float, sigma_ssim: float, rule: LabelRule = LabelRule(),
                  draws: int = 50, seed: int = 0) -> dict:
    """What a set of labelled renders allows a scorer that never sees the ground truth.

    The accuracy and ROC AUC of a scorer that knew each render's PSNR and SSIM up to Gaussian
    errors of ``sigma_db`` and ``sigma_ssim`` (independent, one draw per render) and applied the
    label rule to those estimates; its score is the larger of the two margins over the rule's
    thresholds, each in its own sigmas. The mean over ``draws`` seeded draws. Renders far from
    both thresholds are labelled right whatever the errors, renders near them are a coin toss:
    the figure says how well the quality of *these* renders must be known, without a
    reference, for a target accuracy (on the mission's held-out renders, about half within a few
    dB of 20). Labels are recomputed from ``psnr_db`` and ``ssim`` with ``rule``.
    """
    p, s = np.asarray(psnr_db, float).ravel(), np.asarray(ssim, float).ravel()
    if len(p) == 0 or len(p) != len(s):
        raise ValueError(f"label_ceiling needs as many PSNR as SSIM values, at least one (got {len(p)} and {len(s)})")
    if not (sigma_db > 0 and sigma_ssim > 0):
        raise ValueError(f"label_ceiling needs positive errors, got sigma_db={sigma_db}, sigma_ssim={sigma_ssim}")
    if draws < 1:
        raise ValueError(f"label_ceiling needs at least one draw, got {draws}")
    y = np.array([rule(a, b) for a, b in zip(p, s)])
    rng = np.random.default_rng(seed)
    acc, auc = [], []
    for _ in range(draws):
        margin = np.maximum((p + rng.normal(0, sigma_db, len(p)) - rule.psnr_db) / sigma_db,
                            (s + rng.normal(0, sigma_ssim, len(s)) - rule.ssim) / sigma_ssim)
        acc.append(float(np.mean((margin >= 0) == (y == 1))))
        auc.append(roc_auc(margin, y))
    return {"sigma_db": sigma_db, "sigma_ssim": sigma_ssim, "accuracy": round(float(np.mean(acc)), 4),
            "roc_auc": round(float(np.mean(auc)), 4) if not np.isnan(auc).any() else float("nan")}
