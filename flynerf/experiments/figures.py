"""The held-out figures of a simulated mission: quantiles, the headline comparisons, where the
worst views go wrong, by altitude, and the CDF figure (the paper's Fig. 5)."""

from __future__ import annotations

import numpy as np

from flynerf.ground.metrics import quantiles
from flynerf.ground.mission.report import plt, png

__all__ = ["ARMS", "COLOURS", "summary_numbers", "by_altitude", "worst_far_error", "headline", "cdf_figure"]

COLOURS = {"I": "#888888", "II": "#d62728", "random": "#1f77b4", "farthest": "#2ca02c", "oracle": "#9467bd"}
ARMS = ("I", "II", "random", "farthest", "oracle")  #: every model a mission may train, in report order


def summary_numbers(ev: dict) -> dict:
    """Quantiles per model and pose set of ``eval/metrics.json``'s views."""
    out = {}
    for key, rows in ev["views"].items():
        set_name, model = key.split("/")
        p = [r["psnr"] for r in rows]
        s = [r["ssim"] for r in rows]
        q = quantiles(p)
        out[key] = {**{f"psnr_{k}": round(v, 3) for k, v in q.items()},
                    **{f"ssim_{k}": round(v, 4) for k, v in quantiles(s).items()},
                    "psnr_mean": round(float(np.mean(p)), 3), "ssim_mean": round(float(np.mean(s)), 4), "n": len(p)}
    return out


def by_altitude(heights, psnr_by_model: dict, bands: int = 3) -> list[dict]:
    """Held-out PSNR per altitude band: where a flight helped and where it did not (a 10%
    quantile says how bad the worst views are, not where they are). ``heights`` (N,) are the
    poses' altitudes, ``psnr_by_model`` maps a model name to its N per-pose PSNRs; the
    altitude range is cut into ``bands`` equal bands (the top one closed). One row per
    non-empty band: its bounds, pose count and each model's mean PSNR."""
    z = np.asarray(heights, float).reshape(-1)
    if bands < 1:
        raise ValueError(f"bands must be at least 1, got {bands}")
    for name, v in psnr_by_model.items():
        if np.shape(v) != z.shape:
            raise ValueError(f"{name}: {np.size(v)} PSNRs for {z.size} poses")
    if z.size == 0:
        return []
    edges = np.linspace(z.min(), z.max(), bands + 1)
    band = np.clip(np.searchsorted(edges, z, side="right") - 1, 0, bands - 1)
    rows = []
    for b in range(bands):
        m = band == b
        if m.any():
            rows.append({"lo_m": round(float(edges[b]), 2), "hi_m": round(float(edges[b + 1]), 2), "n": int(m.sum()),
                         **{name: round(float(np.mean(np.asarray(v, float)[m])), 3) for name, v in psnr_by_model.items()}})
    return rows


def worst_far_error(rows: list[dict], fraction: float = 0.1) -> dict | None:
    """Where the worst views go wrong: over the ``fraction`` of ``rows`` (per-view metrics with
    ``psnr``, ``far_error`` and ``far_pixels``, as :func:`flynerf.experiments.heldout.eval_model` writes them) with
    the lowest PSNR, the share of their summed squared error that lies on far background or
    sky (each view's mean squared error is ``10^(-psnr/10)``), and the share of their pixels
    that show it. None when the rows carry no ``far_error`` (a folder from before it)."""
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must lie in (0, 1], got {fraction}")
    if not rows or any("far_error" not in r for r in rows):
        return None
    psnr = np.array([r["psnr"] for r in rows], float)
    k = max(1, int(round(fraction * len(rows))))
    worst = np.argsort(psnr, kind="stable")[:k]
    mse = 10.0 ** (-np.minimum(psnr[worst], 1e3) / 10.0)
    far = np.array([rows[i]["far_error"] for i in worst], float)
    pixels = np.array([rows[i]["far_pixels"] for i in worst], float)
    return {"n": int(k), "far_error": round(float((mse * far).sum() / mse.sum()), 4),
            "far_pixels": round(float(pixels.mean()), 4)}


def headline(numbers: dict) -> dict:
    """The comparisons the mission is judged by, on the held-out 10% PSNR quantile: flight II's
    rise over flight I (``psnr_q10_rise``) and its lead over each baseline trained with the same
    number of extra images (``psnr_q10_lead_<arm>``), in dB; only those whose figures exist."""
    out = {}
    ii = numbers.get("psnr_q10_II")
    if ii is None:
        return out
    if numbers.get("psnr_q10_I") is not None:
        out["psnr_q10_rise"] = round(ii - numbers["psnr_q10_I"], 3)
    for arm in ARMS:
        if arm not in ("I", "II") and numbers.get(f"psnr_q10_{arm}") is not None:
            out[f"psnr_q10_lead_{arm}"] = round(ii - numbers[f"psnr_q10_{arm}"], 3)
    return out


def cdf_figure(ev: dict, set_name: str) -> str:
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for key, rows in ev["views"].items():
        s, model = key.split("/")
        if s != set_name:
            continue
        for ax, metric in zip(axes, ("psnr", "ssim")):
            v = np.sort([r[metric] for r in rows])
            ax.step(v, np.arange(1, len(v) + 1) / len(v), where="post", label=f"flight {model}" if model in ("I", "II")
                    else f"{model} extra", color=COLOURS.get(model))
    for ax, metric in zip(axes, ("PSNR (dB)", "SSIM")):
        ax.set_xlabel(metric)
        ax.set_ylabel("fraction of views")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    fig.suptitle(f"CDF over {set_name} poses")
    return png(fig)
