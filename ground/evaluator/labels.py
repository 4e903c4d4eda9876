"""The paper's quality label for a render with ground truth.

A render is *low quality* (0) when SSIM < 0.7 **and** PSNR < 20 dB, *high quality* (1)
otherwise. The paper's text ("an SSIM threshold of less than 0.7 and a PSNR value below 20")
can be read with "or"; its Table I settles it: a render at 17.0 dB / SSIM 0.73 is scored high,
which only the "and" reading allows. Both thresholds are configurable.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["LabelRule", "label"]


@dataclass(frozen=True)
class LabelRule:
    psnr_db: float = 20.0
    ssim: float = 0.7

    def __call__(self, psnr_db: float, ssim: float) -> int:
        return 0 if (ssim < self.ssim and psnr_db < self.psnr_db) else 1


def label(psnr_db: float, ssim: float, rule: LabelRule = LabelRule()) -> int:
    return rule(psnr_db, ssim)
