"""The result of detecting a target in one image: :class:`Detection`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rigcal.detect.patterns import PatternSpec
from rigcal.errors import InputError


@dataclass
class Detection:
    """Points of one target found in one image.

    ``point_ids`` index ``spec.object_points()``; ``image_points`` follow the rigcal pixel
    convention ((0, 0) = centre of the upper-left pixel, the convention of OpenCV's corner and
    blob coordinates as well); ``object_points`` are the matching target points (z = 0).
    ``message`` says why nothing (or little) was found, or notes something the user should know;
    it is ``""`` when all is fine. ``method`` names what found the points (chessboards: ``"classic"``
    for ``cv2.findChessboardCorners``, ``"sb"`` for the ``cv2.findChessboardCornersSB`` fallback;
    ``"circles"``, ``"charuco"``; ``""`` when nothing was found or the detector does not say).
    ``dropped`` counts the refined corners dropped as gross (they ran off during refinement or
    break the grid's local homography, :mod:`rigcal.detect.consistency`; the message says so),
    ``dropped_points`` holds their positions (for the overlay).
    """

    image_size: tuple[int, int]       # (width, height)
    point_ids: NDArray[np.int64]      # (n,)
    image_points: NDArray[np.float64]  # (n, 2)
    object_points: NDArray[np.float64]  # (n, 3)
    message: str = ""
    method: str = ""
    dropped: int = 0                   # corners dropped after refinement (rigcal.detect.consistency)
    dropped_points: NDArray[np.float64] | None = None  # (dropped, 2) their refined positions, if known

    def __post_init__(self) -> None:
        self.image_size = (int(self.image_size[0]), int(self.image_size[1]))
        self.point_ids = np.asarray(self.point_ids, dtype=np.int64).reshape(-1)
        self.image_points = np.asarray(self.image_points, dtype=np.float64).reshape(-1, 2)
        self.object_points = np.asarray(self.object_points, dtype=np.float64).reshape(-1, 3)
        self.dropped = int(self.dropped)
        self.dropped_points = (np.zeros((0, 2)) if self.dropped_points is None
                               else np.asarray(self.dropped_points, dtype=np.float64).reshape(-1, 2))
        n = len(self.point_ids)
        if len(self.image_points) != n or len(self.object_points) != n:
            raise InputError(f"Detection needs one image and one object point per id: {n} ids, "
                             f"{len(self.image_points)} image points, {len(self.object_points)} object points")

    @property
    def found(self) -> bool:
        """True when at least one point was detected."""
        return len(self.point_ids) > 0

    @property
    def n_points(self) -> int:
        return len(self.point_ids)


def empty_detection(image_size: tuple[int, int], message: str, method: str = "") -> Detection:
    """A detection with 0 points and the reason."""
    return Detection(image_size, np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 3)), message, method)


def make_detection(spec: PatternSpec, image_size: tuple[int, int], ids: NDArray[np.int64],
                   image_points: NDArray[np.float64], message: str = "", method: str = "") -> Detection:
    """A detection of ``spec`` with the object points looked up by id (ids sorted ascending)."""
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    pts = np.asarray(image_points, dtype=np.float64).reshape(-1, 2)
    order = np.argsort(ids, kind="stable")
    _, xyz = spec.object_points()
    return Detection(image_size, ids[order], pts[order], xyz[ids[order]], message, method)
