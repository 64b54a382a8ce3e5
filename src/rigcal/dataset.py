"""Observations: which camera saw which target point where, at which station.

* :class:`View` — one camera's points at one station: object points (target frame, e.g. mm), image
  points (pixels, (0, 0) = centre of the upper-left pixel), point ids, image size (width, height).
  A view may hold 0 points (the camera did not see the target there).
* :class:`Station` — one placement of the rig / robot: one view per camera in rig order, and the
  optional positioning-system reading ``T_world_tcp`` (maps TCP points into the world frame).
* :class:`Dataset` — the stations and the camera names; :meth:`Dataset.observations` flattens it
  into the arrays the solver works on.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass
class View:
    """One camera's detected points at one station."""

    object_points: Array            # (N, 3) in the target frame
    image_points: Array             # (N, 2) pixels
    image_size: tuple[int, int]     # (width, height)
    point_ids: NDArray[np.int64] | None = None  # (N,) stable ids (index in the target); default 0..N-1

    def __post_init__(self) -> None:
        self.object_points = np.asarray(self.object_points, dtype=float).reshape(-1, 3)
        self.image_points = np.asarray(self.image_points, dtype=float).reshape(-1, 2)
        if len(self.object_points) != len(self.image_points):
            raise ValueError(f"{len(self.object_points)} object points but {len(self.image_points)} image points")
        if self.point_ids is None:
            self.point_ids = np.arange(len(self.object_points), dtype=np.int64)
        self.point_ids = np.asarray(self.point_ids, dtype=np.int64).reshape(-1)
        if len(self.point_ids) != len(self.object_points):
            raise ValueError("point_ids must have one id per point")
        self.image_size = (int(self.image_size[0]), int(self.image_size[1]))

    @property
    def n_points(self) -> int:
        return len(self.object_points)


@dataclass
class Station:
    """One placement: a :class:`View` per camera (rig order) and the optional ``T_world_tcp`` reading."""

    views: list[View]
    T_world_tcp: Array | None = None
    name: str = ""

    def __post_init__(self) -> None:
        if self.T_world_tcp is not None:
            self.T_world_tcp = np.asarray(self.T_world_tcp, dtype=float).reshape(4, 4)


@dataclass
class Observations:
    """All points of a dataset as flat arrays (one row per observed point)."""

    station: NDArray[np.int64]   # (M,) station index
    camera: NDArray[np.int64]    # (M,) camera index
    point_id: NDArray[np.int64]  # (M,) point id within its view
    object_points: Array         # (M, 3)
    image_points: Array          # (M, 2)

    def __len__(self) -> int:
        return len(self.station)


@dataclass
class Dataset:
    """Stations of a camera rig looking at a calibration target."""

    stations: list[Station]
    camera_names: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.stations:
            raise ValueError("a dataset needs at least one station")
        n = len(self.stations[0].views)
        for i, s in enumerate(self.stations):
            if len(s.views) != n:
                raise ValueError(f"station {i} has {len(s.views)} cameras, station 0 has {n}")
        if not self.camera_names:
            self.camera_names = [f"cam{i}" for i in range(n)]
        if len(self.camera_names) != n:
            raise ValueError(f"{len(self.camera_names)} camera names for {n} cameras")

    @property
    def n_cameras(self) -> int:
        return len(self.camera_names)

    @property
    def n_stations(self) -> int:
        return len(self.stations)

    def image_size(self, camera: int) -> tuple[int, int]:
        """Image size of a camera (from its first view)."""
        return self.stations[0].views[camera].image_size

    def observations(self) -> Observations:
        """Flatten into per-point arrays, ordered by station, then camera, then point."""
        st, cam, pid, X, uv = [], [], [], [], []
        for s, station in enumerate(self.stations):
            for c, view in enumerate(station.views):
                n = view.n_points
                st.append(np.full(n, s, np.int64))
                cam.append(np.full(n, c, np.int64))
                pid.append(view.point_ids)
                X.append(view.object_points)
                uv.append(view.image_points)
        return Observations(np.concatenate(st), np.concatenate(cam), np.concatenate(pid),
                            np.concatenate(X).reshape(-1, 3), np.concatenate(uv).reshape(-1, 2))

    def is_planar(self, tol: float = 1e-9) -> bool:
        """True when every object point lies on one plane z = const (a planar target)."""
        z = np.concatenate([v.object_points[:, 2] for s in self.stations for v in s.views])
        return bool(z.size == 0 or np.ptp(z) <= tol * max(1.0, np.abs(z).max()))

    def has_tcp(self) -> bool:
        """True when every station carries a world->TCP reading."""
        return all(s.T_world_tcp is not None for s in self.stations)
