"""The chi-square distribution's survival function, without scipy.stats (whose import costs most of a second
of every command's start-up).

For ``k`` degrees of freedom and ``x >= 0``, ``Q(x; k) = P(X > x)`` is the regularised upper incomplete
gamma function ``Q(k/2, x/2)``; for whole ``k`` it has the closed forms (Abramowitz & Stegun 26.4.4,
26.4.5)::

    k even:  Q = exp(-x/2) sum_{i=0}^{k/2-1} (x/2)^i / i!
    k odd:   Q = erfc(sqrt(x/2)) + exp(-x/2) sum_{i=1}^{(k-1)/2} (x/2)^(i-1/2) / Gamma(i + 1/2)

summed here in logarithms (large ``x`` and ``k`` neither overflow nor lose the small tail).  This
module imports nothing of rigcal.
"""

from __future__ import annotations

import math

__all__ = ["chi2_sf"]


def chi2_sf(x: float, dof: int) -> float:
    """``P(X > x)`` for a chi-square variable ``X`` with ``dof`` (a whole number >= 1) degrees of freedom.

    >>> round(chi2_sf(3.841458820694124, 1), 6)
    0.05
    >>> round(chi2_sf(18.307038053275146, 10), 6)
    0.05
    >>> chi2_sf(0.0, 3)
    1.0
    """
    k = int(dof)
    if k != dof or k < 1:
        raise ValueError(f"dof must be a whole number >= 1, got {dof!r}")
    x = float(x)
    if not x > 0.0:
        return 1.0
    if math.isinf(x):
        return 0.0
    h = 0.5 * x
    if k % 2 == 0:
        logs = [i * math.log(h) - math.lgamma(i + 1.0) for i in range(k // 2)]
        base = 0.0
    else:
        logs = [(i - 0.5) * math.log(h) - math.lgamma(i + 0.5) for i in range(1, (k - 1) // 2 + 1)]
        base = math.erfc(math.sqrt(h))
    if not logs:
        return min(1.0, base)
    top = max(logs)
    series = math.exp(top - h) * sum(math.exp(v - top) for v in logs)
    return min(1.0, base + series)
