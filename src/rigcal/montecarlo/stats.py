"""Statistics of Monte Carlo samples: the Anderson-Darling normality test and convergence series.

Anderson-Darling with the mean and variance estimated from the sample (Stephens' case 3): with ``z``
the sorted standardised sample and Phi the normal CDF,
``A^2 = -n - (1/n) sum_i (2i - 1) (ln Phi(z_i) + ln(1 - Phi(z_{n+1-i})))``, modified
``A*^2 = A^2 (1 + 0.75/n + 2.25/n^2)``, and its p-value by D'Agostino & Stephens' approximation
(*Goodness-of-Fit Techniques*, 1986, table 4.9) in four ranges of A*^2.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.special import log_ndtr

Array = NDArray[np.float64]

#: the trial counts at which the convergence series is sampled (and the total)
CONVERGENCE_POINTS = (10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000, 20000, 50000)


def anderson_darling(x: Array) -> tuple[float, float]:
    """``(A*^2, p)`` of the normality test of sample ``x`` (finite values; NaN with fewer than 8)."""
    x = np.sort(np.asarray(x, dtype=float)[np.isfinite(x)])
    n = x.size
    if n < 8:
        return float("nan"), float("nan")
    sd = x.std(ddof=1)
    if not sd > 0:
        return float("inf"), 0.0
    z = (x - x.mean()) / sd
    i = np.arange(1, n + 1)
    a2 = -n - np.sum((2 * i - 1) * (log_ndtr(z) + log_ndtr(-z[::-1]))) / n
    a = a2 * (1 + 0.75 / n + 2.25 / n ** 2)
    if a >= 0.6:
        p = math.exp(1.2937 - 5.709 * a + 0.0186 * a * a)
    elif a >= 0.34:
        p = math.exp(0.9177 - 4.279 * a - 1.38 * a * a)
    elif a >= 0.2:
        p = 1 - math.exp(-8.318 + 42.796 * a - 59.938 * a * a)
    else:
        p = 1 - math.exp(-13.436 + 101.14 * a - 223.73 * a * a)
    return float(a), float(min(max(p, 0.0), 1.0))


def convergence(x: Array) -> dict[str, list[float]]:
    """Mean and std of the first n trials at :data:`CONVERGENCE_POINTS` (and n = all)."""
    x = np.asarray(x, dtype=float)
    ns = [n for n in CONVERGENCE_POINTS if n < x.size] + [x.size]
    out: dict[str, list[float]] = {"n": [], "mean": [], "std": []}
    for n in ns:
        v = x[:n][np.isfinite(x[:n])]
        out["n"].append(int(n))
        out["mean"].append(float(v.mean()) if v.size else float("nan"))
        out["std"].append(float(v.std(ddof=1)) if v.size > 1 else float("nan"))
    return out
