"""Board warp: the calibration target's departure from a plane, estimated jointly in Stage 1.

Real boards are not flat (printed on paper, glued on wood or glass, sagging in a frame), and a warp of
a millimetre over half a metre biases the intrinsics well beyond their standard deviations
(docs/lens-models.md).  With the board's own coordinates normalised over its extent,
``xn = 2 (x - x0) / (x1 - x0) - 1`` and ``yn`` alike (both in [-1, 1]), a point's height above the
board's plane is::

    paraboloid (2 coefficients, mrcal's board deflection):
        dz = c1 (1 - xn^2) + c2 (1 - yn^2)
    cubic5 (5 coefficients): the paraboloid plus the saddle and the two twists
        dz = c1 (1 - xn^2) + c2 (1 - yn^2) + c3 xn yn + c4 xn (1 - yn^2) + c5 yn (1 - xn^2)

Every basis function is zero at the board's corners or centred on it, and none is a plane (constant,
xn, yn): a plane is the station pose, and would make the problem singular.  The coefficients are in
the target's length unit; ``c1 = 1`` lifts the centre of the board's middle row 1 unit.  The warp
moves every point along the board's normal (its z axis): ``X' = X + dz e_z``.  Stage 1 estimates the
coefficients with the intrinsics (``Stage1Options.board_warp``): they are global parameters named
``board.warp1`` ..., with their covariance like any other.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rigcal.errors import InputError

Array = NDArray[np.float64]

#: warp kind -> number of coefficients
WARP_KINDS: dict[str, int] = {"none": 0, "paraboloid": 2, "cubic5": 5}
#: the board's points must be planar to this fraction of its extent for a warp to be estimated
PLANAR_TOL = 1e-9


def check_warp_kind(kind: str) -> str:
    """``kind`` validated (``"2"`` and ``"5"`` are accepted for paraboloid and cubic5)."""
    kind = {"2": "paraboloid", "5": "cubic5", "": "none"}.get(str(kind).strip(), str(kind).strip())
    if kind not in WARP_KINDS:
        raise InputError(f"board warp {kind!r} is not one rigcal knows ({', '.join(WARP_KINDS)})", option="board_warp")
    return kind


def warp_names(kind: str) -> list[str]:
    """The global parameter names of the warp's coefficients."""
    return [f"board.warp{i + 1}" for i in range(WARP_KINDS[check_warp_kind(kind)])]


def board_extent(object_points: Array) -> tuple[Array, Array]:
    """``(lo, hi)`` (2,) of the board's x, y; InputError when its points are not on the plane z = 0 (a
    3-D target has no warp to estimate) or span no area."""
    X = np.asarray(object_points, dtype=float).reshape(-1, 3)
    lo, hi = X[:, :2].min(axis=0), X[:, :2].max(axis=0)
    span = float(np.max(hi - lo))
    if not np.all(hi - lo > 0):
        raise InputError("a board warp needs a target that spans an area in x and y")
    if np.max(np.abs(X[:, 2])) > PLANAR_TOL * span:
        raise InputError("a board warp is estimated for a planar target (its points at z = 0); this target is 3-D",
                         option="board_warp")
    return lo, hi


def warp_basis(xy: Array, lo: Array, hi: Array, kind: str) -> Array:
    """The basis functions (M, n) of ``kind`` at board points ``xy`` (M, 2) (module docstring)."""
    n = WARP_KINDS[check_warp_kind(kind)]
    xy = np.asarray(xy, dtype=float)
    xn = 2.0 * (xy[:, 0] - lo[0]) / (hi[0] - lo[0]) - 1.0
    yn = 2.0 * (xy[:, 1] - lo[1]) / (hi[1] - lo[1]) - 1.0
    cols = [1.0 - xn * xn, 1.0 - yn * yn, xn * yn, xn * (1.0 - yn * yn), yn * (1.0 - xn * xn)]
    return np.stack(cols[:n], axis=1) if n else np.zeros((len(xy), 0))


def warped_points(X: Array, coefficients: Array, lo: Array, hi: Array) -> Array:
    """Board points ``X`` (M, 3) moved along the board's normal by the warp of ``coefficients`` (2 or 5)."""
    c = np.asarray(coefficients, dtype=float)
    kind = {2: "paraboloid", 5: "cubic5", 0: "none"}.get(len(c))
    if kind is None:
        raise InputError(f"a board warp has 2 or 5 coefficients, got {len(c)}")
    out = np.array(X, dtype=float, copy=True)
    out[:, 2] += warp_basis(out[:, :2], lo, hi, kind) @ c
    return out
