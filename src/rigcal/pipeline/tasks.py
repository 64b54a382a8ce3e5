"""The per-image tasks of the detection and refinement jobs, as run on batch workers.

Each task takes a small picklable description of its work (a path, the pattern, options) and
returns a small picklable result; nothing is raised for a problem with one image: the result says
what went wrong in one line (``problem``), so that one bad image never stops a batch
(:mod:`rigcal.pipeline.batch`).  Overlays are written by the task itself, so that no image travels back
to the client; the files must therefore be visible to the workers.
"""

from __future__ import annotations

import os
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def detector() -> Any:
    """The :mod:`rigcal.detect` module, imported on first use (tests may substitute a fake)."""
    from rigcal import detect  # OpenCV: loaded by the image tasks only, not by a .pts calibration

    return detect


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


# --------------------------------------------------------------------------------------------
# detection
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class DetectTask:
    """Detect ``spec`` in one image; write an overlay to ``overlay`` when given."""

    path: Path
    spec: Any                       # rigcal.detect.PatternSpec
    refine: bool = True
    overlay: Path | None = None


@dataclass
class ImageDetection:
    """What one image gave: its size (None when unreadable), the points found, and the verdict.

    ``problem`` is the one-line reason when the image gives no points (or its overlay could not be
    written); ``message`` is the detector's own message.
    """

    path: Path
    image_size: tuple[int, int] | None
    point_ids: NDArray[np.int64]
    image_points: Array
    object_points: Array
    message: str = ""
    problem: str | None = None
    overlay: Path | None = None
    dropped: int = 0          # corners dropped as gross after refinement (Detection.dropped)
    method: str = ""           # what found the points (Detection.method: classic, sb, circles, charuco)

    @property
    def n_points(self) -> int:
        return len(self.point_ids)

    @classmethod
    def failed(cls, path: Path, problem: str, image_size: tuple[int, int] | None = None) -> "ImageDetection":
        return cls(path, image_size, np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 3)),
                   problem=_one_line(problem))


def write_image_file(path: Path, image: np.ndarray) -> None:
    """Encode ``image`` by the extension of ``path`` and move it into place (replacing a file).

    The caller checked beforehand that replacing is allowed; the write itself is atomic.
    """
    import cv2  # OpenCV: loaded by the image tasks only

    ok, data = cv2.imencode(path.suffix or ".png", image)
    if not ok:
        raise OSError(f"cannot encode an image as {path.suffix}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        tmp.write_bytes(data.tobytes())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _write_overlay(task: DetectTask, detection: Any) -> str | None:
    """Draw and write the overlay of one detection; the problem in one line, or None."""
    try:
        image = detector().load_image(task.path)
        write_image_file(task.overlay, detector().draw_overlay(image, detection, task.spec))
    except (OSError, ValueError) as e:
        return f"overlay not written: {_one_line(e)}"
    return None


def detect_task(task: DetectTask) -> ImageDetection:
    """Run the detector on one image (never raises for a bad image; see :class:`ImageDetection`)."""
    try:
        det = detector().detect_file(task.path, task.spec, refine=task.refine)
    except (ValueError, OSError) as e:      # DetectionError is a ValueError
        return ImageDetection.failed(task.path, _one_line(e))
    size = (int(det.image_size[0]), int(det.image_size[1]))
    ids = np.asarray(det.point_ids, dtype=np.int64).reshape(-1)
    uv = np.asarray(det.image_points, dtype=float).reshape(-1, 2)
    xyz = np.asarray(det.object_points, dtype=float).reshape(-1, 3)
    message = _one_line(det.message)
    if not (np.all(np.isfinite(uv)) and np.all(np.isfinite(xyz))) or not len(ids) == len(uv) == len(xyz):
        return ImageDetection.failed(task.path, "the detector returned invalid points", size)
    problem = None if len(ids) else (message or f"no {task.spec} found")
    out = ImageDetection(task.path, size, ids, uv, xyz, message, problem,
                         dropped=int(getattr(det, "dropped", 0) or 0),
                         method=str(getattr(det, "method", "") or ""))
    if task.overlay is not None:
        overlay_problem = _write_overlay(task, det)
        if overlay_problem is None:
            out.overlay = task.overlay
        elif out.problem is None:
            out.problem = overlay_problem
    return out


# --------------------------------------------------------------------------------------------
# refinement
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RefineTask:
    """Refine the points of one view against its image."""

    path: Path
    image_points: Array
    image_size: tuple[int, int]     # the size the .pts file records, checked against the image
    spec: Any
    window: int | None = None
    object_points: Array | None = None      # for the perspective-bias correction of circle centres


@dataclass
class RefinedView:
    """The refined points of one view (``None`` with a ``problem`` when it could not be refined)."""

    path: Path
    image_points: Array | None
    problem: str | None = None


def refine_task(task: RefineTask) -> RefinedView:
    """Refine one view's points (never raises for a bad image; see :class:`RefinedView`)."""
    try:
        gray = detector().load_image(task.path)
    except (ValueError, OSError) as e:
        return RefinedView(task.path, None, _one_line(e))
    h, w = gray.shape[:2]
    if tuple(task.image_size) not in ((w, h), (0, 0)):
        return RefinedView(task.path, None, f"the image is {w}x{h}, the .pts file says "
                                            f"{task.image_size[0]}x{task.image_size[1]}")
    try:
        refined = detector().refine_points(gray, np.asarray(task.image_points, float), task.spec, window=task.window,
                                           object_points=task.object_points)
    except (ValueError, OSError) as e:
        return RefinedView(task.path, None, f"refinement failed: {_one_line(e)}")
    refined = np.asarray(refined, dtype=float).reshape(-1, 2)
    if refined.shape != np.shape(task.image_points) or not np.all(np.isfinite(refined)):
        return RefinedView(task.path, None, "refinement returned invalid points")
    return RefinedView(task.path, refined)
