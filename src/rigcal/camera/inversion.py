"""Newton inversion of a 2-D distortion on component arrays, shared by the lens models.

The models map normalised (or stereographic) points ``(x, y)`` to distorted ones; their unprojection
solves ``f(x, y) = (t_x, t_y)`` point by point, all points at once.
"""

from __future__ import annotations

import numpy as np


def newton_invert_2d(f, tx, ty, max_iterations: int = 50, tol: float = 1e-26):
    """Solve ``f(x, y)[:2] = (tx, ty)`` by Newton's method from ``(tx, ty)``; ``f`` returns
    ``(fx, fy, j00, j01, j10, j11)``.  NaN where it does not converge or lands on a fold (non-positive
    Jacobian determinant)."""
    tx = np.asarray(tx, dtype=float).ravel()
    ty = np.asarray(ty, dtype=float).ravel()
    x, y = tx.copy(), ty.copy()
    active = np.arange(x.size)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for _ in range(max_iterations):
            xa, ya = x[active], y[active]
            fx, fy, j00, j01, j10, j11 = f(xa, ya)
            ex, ey = fx - tx[active], fy - ty[active]
            todo = ~(ex * ex + ey * ey < tol)
            if not todo.any():
                break
            det = j00 * j11 - j01 * j10
            x[active] = np.where(todo, xa - (j11 * ex - j01 * ey) / det, xa)
            y[active] = np.where(todo, ya - (j00 * ey - j10 * ex) / det, ya)
            active = active[todo]
        fx, fy, j00, j01, j10, j11 = f(x, y)
        ok = ((fx - tx) ** 2 + (fy - ty) ** 2 < 1e6 * tol) & (j00 * j11 - j01 * j10 > 0)
    x[~ok] = np.nan
    y[~ok] = np.nan
    return x, y
