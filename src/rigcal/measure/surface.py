"""A triangle mesh of a measured surface patch (seed 003's reverse engineering of a surface).

The points (n, 3) of a patch that is a graph over some plane — a part, a sheet, a face seen from the
cameras — are meshed by the Delaunay triangulation of their projections into their least-squares
plane (the plane through the centroid normal to the smallest principal direction); triangles whose
longest edge exceeds ``max_edge`` (default: 3x the median edge) are dropped, as are flat ones (three
points on a line of the outline), so that holes and the
concave outline are not bridged.  Faces index the points, oriented so that their normals point along
the plane's normal.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rigcal.errors import DegenerateDataError


def mesh_surface(points: ArrayLike, max_edge: float | None = None) -> NDArray[np.int64]:
    """Triangles (k, 3) of the finite ``points`` (n, 3) (module docstring); indices into ``points``."""
    from scipy.spatial import Delaunay, QhullError  # scipy.spatial: only when a mesh is asked for

    X = np.asarray(points, dtype=float)
    ok = np.flatnonzero(np.isfinite(X).all(axis=1))
    if len(ok) < 3:
        raise DegenerateDataError(f"a mesh needs at least 3 measured points, got {len(ok)}")
    P = X[ok]
    c = P.mean(axis=0)
    _, s, Vt = np.linalg.svd(P - c, full_matrices=False)
    if s[1] <= 1e-9 * s[0]:
        raise DegenerateDataError("the points lie on a line: no surface to mesh")
    uv = (P - c) @ Vt[:2].T
    try:
        tri = Delaunay(uv).simplices
    except QhullError:
        raise DegenerateDataError("the points do not span a surface patch (Delaunay failed)") from None
    edges = np.stack([np.linalg.norm(P[tri[:, i]] - P[tri[:, (i + 1) % 3]], axis=1) for i in range(3)], axis=1)
    limit = 3.0 * float(np.median(edges)) if max_edge is None else float(max_edge)
    n = np.cross(P[tri[:, 1]] - P[tri[:, 0]], P[tri[:, 2]] - P[tri[:, 0]])
    area = 0.5 * np.linalg.norm(n, axis=1)
    keep = (edges.max(axis=1) <= limit) & (area > 1e-9 * float(np.median(edges)) ** 2)   # no slivers
    tri, n = tri[keep], n[keep]
    flip = n @ Vt[2] < 0
    tri[flip] = tri[flip][:, ::-1]
    return ok[tri].astype(np.int64)
