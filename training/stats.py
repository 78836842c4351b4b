"""Means and 95% confidence intervals over episodes (Student t)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["mean_ci95", "t_quantile_975"]

def t_quantile_975(dof: int) -> float:
    """Student-t 0.975 quantile (Hill's 1970 series; error < 1e-3 for dof >= 3)."""
    if dof < 1:
        return math.nan
    exact = {1: 12.7062, 2: 4.3027}
    if dof in exact:
        return exact[dof]
    z = 1.959963984540054
    v = float(dof)
    return (z + (z**3 + z) / (4 * v) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * v**2)
            + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * v**3)
            + (79 * z**9 + 776 * z**7 + 1482 * z**5 - 1920 * z**3 - 945 * z) / (92160 * v**4))


def mean_ci95(values: Sequence[float]) -> tuple[float, float]:
    """Mean and the half-width of its 95% t confidence interval (NaN half-width for n < 2)."""
    x = np.asarray(values, dtype=np.float64)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan
    if x.size < 2:
        return float(x.mean()), math.nan
    mean = float(x.mean())
    half = float(t_quantile_975(x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))
    # identical episodes (deterministic scenarios) leave float round-off, not spread
    return mean, 0.0 if half <= 1e-12 * max(1.0, abs(mean)) else half
