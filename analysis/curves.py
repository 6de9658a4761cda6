"""Learning curves of trainings (unshaped episode lengths), their area and their CI bands."""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np


def step_grid(total_steps: int, *, points: int = 200) -> np.ndarray:
    """``points`` evenly spaced env steps in (0, total_steps], shape (points,) int64."""
    return np.linspace(total_steps / points, total_steps, points).round().astype(np.int64)


def trailing_mean_curve(
    end_steps: Sequence[int] | np.ndarray, lengths: Sequence[float] | np.ndarray, *,
    grid: np.ndarray, window: int = 100,
) -> np.ndarray:
    """Mean length of the last ``window`` episodes finished by each grid step.

    Args:
        end_steps: (n_episodes,) env step at which each episode ended, non-decreasing.
        lengths: (n_episodes,) unshaped episode lengths.
        grid: (m,) env steps.
    Returns:
        (m,) float64; NaN before the first episode has ended.
    """
    ends = np.asarray(end_steps, dtype=np.int64)
    vals = np.asarray(lengths, dtype=float)
    done = np.searchsorted(ends, grid, side="right")  # episodes finished by each grid step
    csum = np.concatenate([[0.0], np.cumsum(vals)])
    start = np.maximum(done - window, 0)
    count = done - start
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (csum[done] - csum[start]) / count
    return np.where(count > 0, out, np.nan)


def normalized_auc(curve: np.ndarray, *, max_value: float = 500.0) -> float:
    """Area under a curve on an even grid, as a fraction of the best possible (``max_value``
    everywhere): the curve's mean over the grid / max_value, with undefined points counted as 0.
    """
    c = np.nan_to_num(np.asarray(curve, dtype=float), nan=0.0)
    return float(c.mean() / max_value) if c.size else float("nan")


def smooth(curve: np.ndarray, *, sigma: float) -> np.ndarray:
    """Gaussian smoothing along the last axis (``scipy.ndimage.gaussian_filter1d``, mode
    'nearest'); NaNs (before the first episode) are filled with the first defined value."""
    from scipy.ndimage import gaussian_filter1d

    c = np.array(curve, dtype=float)
    if sigma <= 0:
        return c
    rows = np.atleast_2d(c)
    for row in rows:
        ok = np.isfinite(row)
        if not ok.any():
            continue
        row[~ok] = row[ok][0]
    out = gaussian_filter1d(rows, sigma=sigma, axis=-1, mode="nearest")
    return out.reshape(c.shape)


def mean_band(
    curves: np.ndarray, *, confidence: float = 0.95, n_resamples: int = 1000, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean curve over runs with a percentile bootstrap band (runs resampled, seeded).

    Args:
        curves: (n_runs, m).
    Returns:
        (mean, low, high), each (m,). With one run the band is the curve itself.
    """
    from scipy.stats import bootstrap

    c = np.asarray(curves, dtype=float)
    mean = np.nanmean(c, axis=0)
    if c.shape[0] < 2:
        return mean, mean.copy(), mean.copy()
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        res = bootstrap((np.nan_to_num(c, nan=0.0),), np.mean, axis=0, vectorized=True,
                        method="percentile", n_resamples=n_resamples,
                        confidence_level=confidence, rng=np.random.default_rng(seed))
    low = np.where(np.isfinite(res.confidence_interval.low), res.confidence_interval.low, mean)
    high = np.where(np.isfinite(res.confidence_interval.high), res.confidence_interval.high, mean)
    return mean, low, high
