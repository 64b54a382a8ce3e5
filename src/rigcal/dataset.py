"""Observations: which camera saw which target point where, at which station.

* :class:`View` — one camera's points at one station: object points (target frame, e.g. mm), image
  points (pixels, (0, 0) = centre of the upper-left pixel), point ids, image size (width, height)
  and, when the points came from an image, that image's path.  A view may hold 0 points (the camera
  did not see the target there).
* :class:`Station` — one placement of the rig / robot: its key ``name`` (the user's own name for it,
  never a renumbering: the image stem ``Image3`` for one camera, the part a rig's image names share,
  ``07`` for ``left07.jpg``/``right07.jpg`` or ``shot3`` for CalLab's ``shot3.left.png``, the file's
  own name for a ``.pts`` file), one view per camera in rig order, and the positioning-system
  reading ``T_world_tcp`` (maps TCP points into the world frame), ``None`` when there is none.
* :class:`Dataset` — the stations and the camera names; :meth:`Dataset.observations` flattens it
  into the arrays the solver works on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from rigcal.arguments import check_instances, is_path, kind_of, paths_text
from rigcal.errors import ArgumentTypeError, InputError
from rigcal.geometry import check_shape

Array = NDArray[np.float64]



def _numbers(values, name: str) -> NDArray[np.float64]:
    """``values`` as a float array, or ArgumentTypeError naming ``name`` (not numpy's "could not convert")."""
    try:
        return np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ArgumentTypeError(f"View takes {name} as an array of numbers, got {type(values).__name__} "
                                f"{values!r:.40}", option=name) from None

@dataclass
class View:
    """One camera's detected points at one station.

    >>> v = View(object_points=[[0, 0, 0], [20, 0, 0]], image_points=[[100.5, 80.0], [140.0, 80.5]],
    ...          image_size=(640, 480))
    >>> v.n_points, v.point_ids.tolist(), v.image_path is None
    (2, [0, 1], True)
    """

    object_points: Array            # (N, 3) in the target frame; (N, 2) is taken as a planar target, z = 0
    image_points: Array             # (N, 2) pixels
    image_size: tuple[int, int]     # (width, height)
    point_ids: NDArray[np.int64] | None = None  # (N,) stable ids (index in the target); default 0..N-1
    image_path: Path | None = None  # the image the points were detected in, when they came from one

    def __post_init__(self) -> None:
        X = _numbers(self.object_points, "object_points")
        if X.size == 0:
            X = X.reshape(0, 3)
        elif X.ndim == 2 and X.shape[1] == 2:       # a planar target given without z: z = 0
            X = np.hstack([X, np.zeros((len(X), 1))])
        self.object_points = check_shape(X, (3,), "object_points", "View", leading=1)
        uv = _numbers(self.image_points, "image_points")
        self.image_points = check_shape(uv.reshape(0, 2) if uv.size == 0 else uv, (2,), "image_points", "View",
                                        leading=1)
        if len(self.object_points) != len(self.image_points):
            raise InputError(f"{len(self.object_points)} object points but {len(self.image_points)} image points")
        if self.point_ids is None:
            self.point_ids = np.arange(len(self.object_points), dtype=np.int64)
        self.point_ids = np.asarray(self.point_ids, dtype=np.int64).reshape(-1)
        if len(self.point_ids) != len(self.object_points):
            raise InputError("point_ids must have one id per point")
        size = self.image_size
        if isinstance(size, (str, bytes)) or not hasattr(size, "__len__") or len(size) != 2:
            raise ArgumentTypeError(f"View takes image_size as (width, height), got {size!r:.40}", option="image_size")
        self.image_size = (int(size[0]), int(size[1]))
        if self.image_path is not None:
            self.image_path = Path(self.image_path)

    @property
    def n_points(self) -> int:
        return len(self.object_points)


@dataclass
class Station:
    """One placement: its key ``name``, a :class:`View` per camera (rig order) and the robot reading.

    ``T_world_tcp`` (4, 4) maps TCP points into the world frame; ``None`` when the station has no
    reading (it stays ``None`` through every file rigcal writes and reads back).
    """

    views: list[View]
    T_world_tcp: Array | None = None
    name: str = ""                  # the station's key: the user's own name for it (module docstring)

    def __post_init__(self) -> None:
        self.views = check_instances(self.views, View, "Station", "views")
        if self.T_world_tcp is not None:
            self.T_world_tcp = check_shape(self.T_world_tcp, (4, 4), "T_world_tcp", "Station", leading=0,
                                           kind="a 4x4 transform")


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
    """Stations of a camera rig looking at a calibration target.

    >>> view = View([[0, 0, 0], [20, 0, 0], [0, 20, 0]], [[10, 10], [50, 10], [10, 50]], (640, 480))
    >>> ds = Dataset([Station([view], name="Image1"), Station([view], name="Image2")], ["left"])
    >>> ds.n_stations, ds.n_cameras, ds.image_size(0)
    (2, 1, (640, 480))
    >>> obs = ds.observations()                  # one row per observed point
    >>> len(obs), obs.station.tolist(), obs.image_points.shape
    (6, [0, 0, 0, 1, 1, 1], (6, 2))
    """

    stations: list[Station]
    camera_names: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.stations = check_instances(self.stations, Station, "Dataset", "stations")
        if not self.stations:
            raise InputError("a dataset needs at least one station")
        n = len(self.stations[0].views)
        for i, s in enumerate(self.stations):
            if len(s.views) != n:
                raise InputError(f"station {i} has {len(s.views)} cameras, station 0 has {n}")
        if not self.camera_names:
            self.camera_names = [f"cam{i}" for i in range(n)]
        if len(self.camera_names) != n:
            raise InputError(f"{len(self.camera_names)} camera names for {n} cameras")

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

    @property
    def station_names(self) -> list[str]:
        """The stations' keys, in station order."""
        return [s.name for s in self.stations]

    def has_tcp(self) -> bool:
        """True when every station carries a world->TCP reading."""
        return all(s.T_world_tcp is not None for s in self.stations)


def check_dataset(value: Any, fn: str) -> Any:
    """``value`` when it is a Dataset, else ArgumentTypeError saying how to get one (from files, from images)."""
    if isinstance(value, Dataset):
        return value
    if is_path(value) or (isinstance(value, (list, tuple)) and len(value) > 0 and all(is_path(v) for v in value)):
        raise ArgumentTypeError(f"{fn} takes a Dataset; read files with rigcal.read_dataset({paths_text(value)})",
                                option="dataset")
    if hasattr(value, "dataset") and hasattr(value, "images"):
        raise ArgumentTypeError(f"{fn} takes a Dataset; a detection report holds it as .dataset", option="dataset")
    raise ArgumentTypeError(f"{fn} takes a Dataset, not {kind_of(value)}: read .pts files with "
                            f"rigcal.read_dataset(path), detect images with rigcal.detect_images(...).dataset, or "
                            f"build one of rigcal.Station and rigcal.View", option="dataset")
