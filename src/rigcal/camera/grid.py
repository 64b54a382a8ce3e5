"""Regular grids of pixel positions over an image (for maps, inverse-model tables and fit checks)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rigcal.errors import InputError

Array = NDArray[np.float64]


#: the two spans of :func:`pixel_grid`: first to last pixel centre, or the whole image to its edges
GRID_EXTENTS = ("centres", "edges")


def pixel_grid(image_size: tuple[int, int], grid: tuple[int, int], extent: str = "centres"
               ) -> tuple[Array, Array, Array]:
    """A regular ``nu x nv`` grid of pixel positions over an image of ``image_size = (width, height)``.

    ``grid = (nu, nv)`` (each >= 2) samples along u and v.  ``extent="centres"`` spans the first to
    the last pixel centre, ``u`` in ``[0, width - 1]``; ``extent="edges"`` the whole image,
    ``[-0.5, width - 0.5]`` (pixel (0, 0) is the centre of the upper-left pixel).  Returns
    ``(u (nu,), v (nv,), uv (nv, nu, 2))`` with ``uv[j, i] = (u[i], v[j])``: row by row from the
    top, so ``uv.reshape(-1, 2)`` runs along u first.

    >>> u, v, uv = pixel_grid((640, 480), (3, 2))
    >>> u, v
    (array([  0. , 319.5, 639. ]), array([  0., 479.]))
    >>> uv.shape, uv[1, 2].tolist()
    ((2, 3, 2), [639.0, 479.0])
    >>> pixel_grid((640, 480), (2, 2), extent="edges")[0].tolist()
    [-0.5, 639.5]
    """
    nu, nv = int(grid[0]), int(grid[1])
    if nu < 2 or nv < 2:
        raise InputError(f"the grid needs at least 2 x 2 points, got {nu}x{nv}")
    if extent not in GRID_EXTENTS:
        raise InputError(f"extent must be one of {', '.join(GRID_EXTENTS)}, got {extent!r}")
    w, h = float(image_size[0]), float(image_size[1])
    lo, hi_w, hi_h = (0.0, w - 1.0, h - 1.0) if extent == "centres" else (-0.5, w - 0.5, h - 0.5)
    u = np.linspace(lo, hi_w, nu)
    v = np.linspace(lo, hi_h, nv)
    uu, vv = np.meshgrid(u, v)
    return u, v, np.stack([uu, vv], axis=-1)


def grid_shape(image_size: tuple[int, int], n_long: int) -> tuple[int, int]:
    """``(nu, nv)``: ``n_long`` samples along the image's longer side and the other in proportion (>= 2).

    >>> grid_shape((640, 480), 65), grid_shape((480, 640), 65)
    ((65, 49), (49, 65))
    """
    w, h = int(image_size[0]), int(image_size[1])
    n_long = int(n_long)
    if w >= h:
        return n_long, max(2, int(round(n_long * h / w)))
    return max(2, int(round(n_long * w / h))), n_long
