"""Data sanity before a solve: image points that no camera can have seen are dropped and said.

A point of a view is *impossible* when its image coordinates are not finite or lie more than
``MARGIN_FRACTION`` of the image's larger side outside the declared image
(``-m <= u <= width - 1 + m``, the same for v, pixel centres at integers): a typo (``u = 6e9``),
a wrong image size, or points of another camera. Left in, one such point ruins the least-squares
solution while the solver reports convergence (issue 11: fx 137 instead of 1410 from one absurd
pixel). The margin is generous (points a detector returns are inside the image; hand-made or
simulated points may be a little outside) so that only impossible points go.

Two stations with exactly the same image points are refused (:func:`check_distinct_stations`): no
two real views agree to the last bit, so it is a copied file, and it would count one view twice and
make the calibration look better determined than it is.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from rigcal.dataset import Dataset, Station, View
from rigcal.errors import InputError

MARGIN_FRACTION = 0.05


def impossible_points(view: View) -> np.ndarray:
    """(n,) True for the points of ``view`` no camera of its image size can have seen (module docstring)."""
    uv = view.image_points
    w, h = view.image_size
    m = MARGIN_FRACTION * max(w, h)
    with np.errstate(invalid="ignore"):
        inside = np.all(np.isfinite(uv), axis=1) & (uv[:, 0] >= -m) & (uv[:, 0] <= w - 1 + m) & \
            (uv[:, 1] >= -m) & (uv[:, 1] <= h - 1 + m)
    return ~inside | ~np.all(np.isfinite(view.object_points), axis=1)


def _any_impossible(dataset: Dataset) -> bool:
    """Whether any view holds an impossible point (one vectorised test over every point)."""
    views = [v for st in dataset.stations for v in st.views if v.n_points]
    if not views:
        return False
    uv = np.concatenate([v.image_points for v in views])
    X = np.concatenate([v.object_points for v in views])
    size = np.repeat(np.array([v.image_size for v in views], dtype=float), [v.n_points for v in views], axis=0)
    m = MARGIN_FRACTION * size.max(axis=1)
    with np.errstate(invalid="ignore"):
        inside = (np.all(np.isfinite(uv), axis=1) & (uv[:, 0] >= -m) & (uv[:, 0] <= size[:, 0] - 1 + m)
                  & (uv[:, 1] >= -m) & (uv[:, 1] <= size[:, 1] - 1 + m) & np.all(np.isfinite(X), axis=1))
    return not bool(inside.all())


def drop_impossible_points(dataset: Dataset) -> tuple[Dataset, list[str]]:
    """The dataset without its impossible points, and one line per view that lost some
    (``"station shot1, camera left: 1 of 70 points outside the 1280x960 image dropped"``)."""
    if not _any_impossible(dataset):              # the usual case, decided over all points at once
        return dataset, []
    lines: list[str] = []
    stations = []
    changed = False
    for s, st in enumerate(dataset.stations):
        views = []
        for c, v in enumerate(st.views):
            bad = impossible_points(v)
            if bad.any():
                changed = True
                name = st.name or f"#{s}"
                lines.append(f"station {name}, camera {dataset.camera_names[c]}: {int(bad.sum())} of {v.n_points} "
                             f"points not finite or outside the {v.image_size[0]}x{v.image_size[1]} image: dropped")
                v = replace(v, object_points=v.object_points[~bad], image_points=v.image_points[~bad],
                            point_ids=v.point_ids[~bad])
            views.append(v)
        stations.append(Station(views, st.T_world_tcp, st.name))
    if not changed:
        return dataset, []
    return Dataset(stations, list(dataset.camera_names)), lines


def check_distinct_stations(dataset: Dataset) -> None:
    """Raise :class:`InputError` when a station holds exactly the image points of an earlier one."""
    seen: dict[bytes, str] = {}
    for s, st in enumerate(dataset.stations):
        if not any(v.n_points for v in st.views):
            continue
        key = b"|".join(np.ascontiguousarray(v.image_points, dtype=np.float64).tobytes() for v in st.views)
        name = st.name or f"#{s}"
        if key in seen:
            raise InputError(f"station {name} holds exactly the points of station {seen[key]} (a copied file?): "
                             "each station must be a view of its own")
        seen[key] = name
