"""Theil-Sen slope with Sen's confidence interval, as ``scipy.stats.theilslopes`` computes them.

Written out here because importing ``scipy.stats`` costs the mocap worker
about 70 MB (PSS) on a 512 MB board, for one function of a dozen lines; the
tests hold it to scipy's result. The slope is the median of all pairwise
slopes; the interval is Sen (1968), eq. 2.6, with its correction for ties.
Sen, P. K. (1968), J. Am. Stat. Assoc. 63, 1379-1389.
"""

from __future__ import annotations

from statistics import NormalDist

import numpy as np


def _tie_sizes(values: np.ndarray) -> np.ndarray:
    """Sizes of the groups of equal values that have two or more members."""
    _, counts = np.unique(values, return_counts=True)
    return counts[counts > 1]


def _tie_term(sizes: np.ndarray) -> float:
    return float(np.sum(sizes * (sizes - 1) * (2 * sizes + 5)))


def theil_sen(y: np.ndarray, x: np.ndarray, alpha: float = 0.95) -> tuple[float, float, float]:
    """Median pairwise slope of y against x, and its ``alpha`` confidence interval: (slope, low, high).

    Units are those of y per unit of x. Needs at least two points with distinct x;
    the interval is (nan, nan) when there are too few pairs to bound it.
    """
    x = np.asarray(x, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    if x.size != y.size:
        raise ValueError(f"x and y must have the same length, got {x.size} and {y.size}")
    dx = x[:, None] - x
    forward = dx > 0
    slopes = np.sort((y[:, None] - y)[forward] / dx[forward])
    if slopes.size == 0:
        raise ValueError("at least two points with distinct x are needed for a slope")
    slope = float(np.median(slopes))
    n = y.size
    variance = (n * (n - 1) * (2 * n + 5) - _tie_term(_tie_sizes(x)) - _tie_term(_tie_sizes(y))) / 18.0
    z = NormalDist().inv_cdf((1.0 - max(alpha, 1.0 - alpha)) / 2.0)
    reach = z * np.sqrt(variance) if variance >= 0 else np.nan
    if not np.isfinite(reach):
        return slope, np.nan, np.nan
    upper = min(int(np.round((slopes.size - reach) / 2.0)), slopes.size - 1)
    lower = max(int(np.round((slopes.size + reach) / 2.0)) - 1, 0)
    return slope, float(slopes[lower]), float(slopes[upper])
