"""The detection job: a set of images -> a :class:`~rigcal.dataset.Dataset` (in memory) and a report.

:func:`detect_images` groups the images into stations and cameras (:mod:`rigcal.pipeline.images`),
runs the detector on every image in parallel (:mod:`rigcal.pipeline.batch`,
:mod:`rigcal.pipeline.tasks`) and returns a :class:`DetectReport` whose ``dataset`` holds the
*usable* stations in station order, i.e. the stations where at least one camera found points (a
station where no camera found anything is skipped and reported).  Each station is named by its key,
the user's own name for it (the image stem for one camera, ``07`` for ``left07.jpg``/``right07.jpg``,
``shot3`` for ``shot3.left.png``; :mod:`rigcal.pipeline.images`); each view keeps its image path,
the image size (from the image even when nothing was found there; from the camera's other images
when the image could not be read), the target points and only the points actually found (0 points
for a camera that found nothing).  No robot reading is known from images: ``T_world_tcp`` is None.

Writing CalLab ``.pts`` files is an output option (``out_dir``, or :func:`write_detections` later):
``<out_dir>/<project><i>.pts`` for i = 0, 1, ... over the usable stations, with the ids of a partial
view as ``# id N`` comments and header comments that record the station's key, the image names and
the pattern, so that reading the files back gives the same station names::

    # rigcal station: 07
    # rigcal images: left07.jpg right07.jpg
    # rigcal pattern: chessboard:9x6:30

Problems with single images (unreadable, corrupt or empty file, no board, a different pattern size,
an image size that differs from the camera's other images) are reported one line per image and the
rest is processed.  Nothing is replaced without ``overwrite=True``; every target (the ``.pts`` files
and the overlays) is checked before the first image is processed.  With ``overwrite=True``, older
``<project><i>.pts`` files beyond the new last station are removed, so that the folder holds
exactly this detection.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from rigcal.arguments import check_paths
from rigcal.dataset import Dataset, Station, View
from rigcal.detect.errors import DetectionError
from rigcal.detect.patterns import PatternSpec
from rigcal.errors import DegenerateDataError, InputError, OutputExistsError
from rigcal.io.pts import STATION_COMMENT, write_pts_folder
from rigcal.pipeline import tasks as detect_tasks
from rigcal.pipeline.batch import BatchInfo, TaskFailure, run_batch
from rigcal.pipeline.images import ImageSet, group_images, natural_key
from rigcal.pipeline.tasks import DetectTask, ImageDetection, detect_task

PathArg = str | PathLike[str]

IMAGES_COMMENT = "rigcal images:"
PATTERN_COMMENT = "rigcal pattern:"


@dataclass
class ImageReport:
    """One image of a detection job: where it belongs, how many points it gave, and why not."""

    path: Path
    camera: str
    station: str
    n_points: int
    message: str            # the problem when ``ok`` is False, else the detector's message
    ok: bool
    dropped: int = 0        # corners dropped as gross after refinement (rigcal.detect.consistency)
    method: str = ""         # what found the points (classic, sb, circles, charuco; "" if none)

    def line(self) -> str:
        """``"<path>: <message>"`` (the one line a problem is reported with; just the message when it
        names the file already)."""
        return self.message if str(self.path) in self.message else f"{self.path}: {self.message}"


@dataclass
class CameraSummary:
    name: str
    images: int
    detected: int
    points: int


@dataclass
class DetectReport:
    """The outcome of :func:`detect_images`."""

    camera_names: list[str]
    images: list[ImageReport]
    pts_files: list[Path] = field(default_factory=list)         # the .pts files written (none unless asked)
    station_keys: list[str] = field(default_factory=list)       # the key of each usable station
    skipped_stations: list[str] = field(default_factory=list)   # keys of stations where nothing was found
    overlays: list[Path] = field(default_factory=list)
    removed: list[Path] = field(default_factory=list)           # stale .pts files removed (overwrite)
    ignored: list[Path] = field(default_factory=list)           # images that matched no camera glob
    pattern: str = ""
    batch: BatchInfo | None = None
    dataset: Dataset | None = None                              # the usable stations (None: there are none)
    comments: list[list[str]] = field(default_factory=list)     # per usable station, its .pts header comments

    @property
    def n_usable_stations(self) -> int:
        return 0 if self.dataset is None else self.dataset.n_stations

    def problems(self) -> list[str]:
        """One line per image that gave no points (or had another problem)."""
        return [r.line() for r in self.images if not r.ok]

    def camera_summary(self) -> list[CameraSummary]:
        out = []
        for name in self.camera_names:
            rows = [r for r in self.images if r.camera == name]
            out.append(CameraSummary(name, len(rows), sum(r.n_points > 0 for r in rows),
                                     sum(r.n_points for r in rows)))
        return out


# --------------------------------------------------------------------------------------------
# targets
# --------------------------------------------------------------------------------------------

def check_project(project: str) -> None:
    """The rule of :func:`rigcal.io.pts.write_pts_folder` for the file-name prefix."""
    if not re.fullmatch(r"[A-Za-z0-9_\-.]*[A-Za-z_\-.]", project):
        raise InputError(f"project {project!r}: use letters, digits, '_', '-', '.', not ending in a "
                         "digit (the station number follows it)")


def existing_station_files(out_dir: Path, project: str) -> list[Path]:
    """The ``<project><i>.pts`` files already in ``out_dir``, in natural order."""
    if not out_dir.is_dir():
        return []
    pattern = re.compile(re.escape(project) + r"[0-9]+\.pts", re.IGNORECASE)
    return sorted((p for p in out_dir.iterdir() if pattern.fullmatch(p.name)), key=lambda p: natural_key(p.name))


def overlay_paths(images: ImageSet, overlays_dir: Path) -> dict[Path, Path]:
    """``image -> overlay`` file: ``<overlays_dir>/<image stem>.png``; ``<camera>-<stem>.png`` when two
    images share a stem, with a counter as the last resort."""
    items = [(images.camera_names[c], p) for _, c, p in images.images()]
    stems = Counter(p.stem.lower() for _, p in items)
    out: dict[Path, Path] = {}
    taken: set[str] = set()
    for camera, p in items:
        name = p.stem if stems[p.stem.lower()] == 1 else f"{camera}-{p.stem}"
        candidate, k = name, 1
        while candidate.lower() in taken:
            candidate, k = f"{name}-{k}", k + 1
        taken.add(candidate.lower())
        out[p] = overlays_dir / f"{candidate}.png"
    return out


def _check_targets(out_dir: Path | None, project: str, overlays: dict[Path, Path], overwrite: bool) -> None:
    """Refuse existing targets (unless ``overwrite``) and an overlay folder that holds input images."""
    if out_dir is not None and out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"{out_dir} is not a folder")
    if not overwrite:
        clash = [] if out_dir is None else existing_station_files(out_dir, project)
        clash += [o for o in overlays.values() if o.exists()]
        if clash:
            raise OutputExistsError(clash[0])
    if overlays:
        folder = next(iter(overlays.values())).parent.resolve()
        if any(p.resolve().parent == folder for p in overlays):
            raise InputError(f"overlay folder {folder} holds input images: choose a folder other than the "
                             "images' own folder", option="overlays")


# --------------------------------------------------------------------------------------------
# assembling stations from the per-image results
# --------------------------------------------------------------------------------------------

def _camera_sizes(images: ImageSet, results: dict[Path, ImageDetection]) -> list[tuple[int, int]]:
    """Per camera the most common image size among its readable images ((0, 0) when none)."""
    sizes = []
    for c in range(images.n_cameras):
        count = Counter(results[p].image_size for _, cc, p in images.images()
                        if cc == c and results[p].image_size is not None)
        sizes.append(max(count, key=lambda s: (count[s], s)) if count else (0, 0))
    return sizes


def _drop_odd_sizes(images: ImageSet, results: dict[Path, ImageDetection], sizes: list[tuple[int, int]]) -> None:
    """An image whose size differs from its camera's usual size gives no points (one camera, one size)."""
    for _, c, p in images.images():
        r = results[p]
        if r.image_size is not None and r.image_size != sizes[c] and r.problem is None:
            w, h = r.image_size
            results[p] = ImageDetection.failed(p, f"the image is {w}x{h}, the other images of camera "
                                                  f"{images.camera_names[c]} are {sizes[c][0]}x{sizes[c][1]}",
                                               r.image_size)


def _station_comments(key: str, paths: Sequence[Path | None], pattern: str) -> list[str]:
    return [f"{STATION_COMMENT} {key}", f"{IMAGES_COMMENT} " + " ".join(p.name if p else "-" for p in paths),
            f"{PATTERN_COMMENT} {pattern}"]


def _as_detection(item: Any, path: Path) -> ImageDetection:
    if isinstance(item, ImageDetection):
        return item
    if isinstance(item, TaskFailure):
        return ImageDetection.failed(path, f"detection failed: {item.message}")
    return ImageDetection.failed(path, f"unexpected result {type(item).__name__}")  # pragma: no cover


def assemble(images: ImageSet, results: dict[Path, ImageDetection], pattern: str
             ) -> tuple[list[Station], list[list[str]], list[str], list[str], list[ImageReport]]:
    """Stations (usable only, named by their keys), their header comments and keys, the skipped keys,
    the image reports."""
    sizes = _camera_sizes(images, results)
    _drop_odd_sizes(images, results, sizes)
    stations, comments, keys, skipped, reports = [], [], [], [], []
    for key, paths in images.stations:
        views = []
        for c, p in enumerate(paths):
            r = results.get(p) if p is not None else None
            if r is None or r.n_points == 0:                                           # the camera's image size
                views.append(View(np.zeros((0, 3)), np.zeros((0, 2)), sizes[c], image_path=p))
            else:
                views.append(View(r.object_points, r.image_points, r.image_size, point_ids=r.point_ids,
                                  image_path=p))
            if r is not None:
                reports.append(ImageReport(p, images.camera_names[c], key, r.n_points,
                                           r.problem if r.problem is not None else r.message, r.problem is None,
                                           dropped=r.dropped, method=r.method))
        if all(v.n_points == 0 for v in views):
            skipped.append(key)
            continue
        stations.append(Station(views=views, T_world_tcp=None, name=key))
        comments.append(_station_comments(key, paths, pattern))
        keys.append(key)
    return stations, comments, keys, skipped, reports


# --------------------------------------------------------------------------------------------
# the job
# --------------------------------------------------------------------------------------------

def resolve_pattern(spec: Any) -> Any:
    """A :class:`rigcal.detect.PatternSpec` from a spec or its text (``"chessboard:9x6:30"``)."""
    return detect_tasks.detector().parse_pattern(spec) if isinstance(spec, str) else spec


def detect_images(paths: Sequence[PathArg], spec: Any, out_dir: PathArg | None = None,
                  camera_globs: Mapping[str, str] | None = None, scheduler: str | None = None,
                  workers: int | None = None, overlays_dir: PathArg | None = None, refine: bool = True,
                  project: str = "shot", overwrite: bool = False, progress: bool = True,
                  dashboard: bool = False) -> DetectReport:
    """Detect ``spec`` in every image of ``paths``: the usable stations as ``report.dataset``.

    ``spec`` is a :class:`rigcal.detect.PatternSpec` or its text (``"chessboard:9x6:30"``).  With
    ``out_dir`` the stations are also written as ``.pts`` files (:func:`write_detections`), with
    ``overlays_dir`` one overlay PNG per image.  ``scheduler``, ``workers`` and ``dashboard`` are those of
    :func:`rigcal.pipeline.batch.run_batch` (by default a small batch runs in this process, a large one
    on a local cluster).  See the module docstring.  Raises :class:`rigcal.errors.InputError` for bad
    input (no images, ambiguous grouping, a bad pattern), :class:`rigcal.errors.OutputExistsError`
    when a target exists and ``overwrite`` is False, :class:`rigcal.pipeline.batch.BatchError` when
    the cluster cannot run.  A chessboard of another size than ``spec``'s in the images raises
    :class:`BoardSizeError` naming the size seen, before the detection runs (:func:`check_board_size`); no
    usable station raises :class:`NoUsableImagesError` with the report attached (nothing is written).
    """
    paths = check_paths(paths, "detect_images")
    spec = resolve_pattern(spec)
    check_project(project)
    images = group_images(list(paths), camera_globs)
    check_board_size(images, spec)
    overlays = overlay_paths(images, Path(overlays_dir)) if overlays_dir is not None else {}
    _check_targets(None if out_dir is None else Path(out_dir), project, overlays, overwrite)

    tasks = [DetectTask(p, spec, refine, overlays.get(p)) for _, _, p in images.images()]
    batch = run_batch(detect_task, tasks, scheduler, workers, progress, description="detecting",
                      dashboard=dashboard)
    results = {t.path: _as_detection(r, t.path) for t, r in zip(tasks, batch.results)}

    pattern = str(spec)
    stations, comments, keys, skipped, reports = assemble(images, results, pattern)
    report = DetectReport(images.camera_names, reports, station_keys=keys, skipped_stations=skipped,
                          overlays=[r.overlay for r in results.values() if r.overlay is not None],
                          ignored=list(images.ignored), pattern=pattern, batch=batch.info, comments=comments)
    if not stations:
        raise NoUsableImagesError(report)
    report.dataset = Dataset(stations=stations, camera_names=list(images.camera_names))
    if out_dir is not None:
        write_detections(report, out_dir, project, overwrite)
    return report


class NoUsableImagesError(DetectionError):
    """No image gave usable points of the pattern: ``report`` (a :class:`DetectReport`, ``dataset`` None)
    says what each image gave; nothing was written."""

    def __init__(self, report: "DetectReport") -> None:
        self.report = report
        super().__init__(f"no image gave usable points of the pattern {report.pattern}; nothing written")

    def __reduce__(self):
        return (type(self), (self.report,))


class BoardSizeError(DetectionError):
    """The images show a chessboard of another size than the pattern's (``seen``: its inner corners)."""

    def __init__(self, message: str, seen: tuple[int, int] | None = None) -> None:
        super().__init__(message)
        self.seen = seen
        self.option = "pattern_size"

    def __reduce__(self):
        return (type(self), (self.message, self.seen))


#: images per camera the board-size check tries the pattern's size on; images it probes at most
SIZE_CHECK_IMAGES = 3
SIZE_PROBE_IMAGES = 60


def _spread(items: list, n: int) -> list:
    """At most ``n`` of ``items``, evenly spread (first and last included)."""
    if len(items) <= n:
        return list(items)
    return [items[round(i * (len(items) - 1) / (n - 1))] for i in range(n)] if n > 1 else items[:1]


def check_board_size(images: ImageSet, spec: PatternSpec) -> None:
    """Before a chessboard detection: BoardSizeError when the images show a board of another size.

    The pattern's size is tried on :data:`SIZE_CHECK_IMAGES` images per camera with the quick classic
    detector (:func:`rigcal.detect.chessboard.classic_board_found`); when none has it, up to
    :data:`SIZE_PROBE_IMAGES` images are asked which board they show
    (:func:`rigcal.detect.chessboard.chessboard_size_seen`) and, when most show one size other than the
    pattern's, the error names it and how many images show it.  Otherwise (the right size, no consistent
    board, an image that cannot be read) nothing is said and the detection runs as asked."""
    if spec.kind != "chessboard":
        return
    # start-up: the detectors (cv2) only when a chessboard job runs
    from rigcal.detect.chessboard import chessboard_size_seen, classic_board_found
    from rigcal.detect.image import load_image  # start-up: as above

    by_camera: dict[int, list[Path]] = {}
    for _, c, p in images.images():
        by_camera.setdefault(c, []).append(p)

    def gray(p: Path):
        try:
            return load_image(p)
        except (DetectionError, OSError):
            return None

    for paths in by_camera.values():
        for p in _spread(paths, SIZE_CHECK_IMAGES):
            g = gray(p)
            if g is None or classic_board_found(g, spec.cols, spec.rows):
                return
    probed = _spread([p for _, _, p in images.images()], SIZE_PROBE_IMAGES)
    seen = [None if g is None else chessboard_size_seen(g) for g in map(gray, probed)]
    counts = Counter(x for x in seen if x is not None)
    if not counts:
        return
    size, k = counts.most_common(1)[0]
    if size == (max(spec.cols, spec.rows), min(spec.cols, spec.rows)) or k < max(2, len(probed) / 2):
        return
    a, b = size if spec.cols >= spec.rows else size[::-1]
    of = f"{k} of {len(probed)} images" + ("" if len(probed) == images.n_images else " tried")
    raise BoardSizeError(f"no {spec.cols}x{spec.rows} chessboard; found {a}x{b} inner corners in {of}: the pattern "
                         f"is chessboard:{a}x{b}:SQUARE (chessboard sizes count inner corners)", (a, b))


def write_detections(report: DetectReport, out_dir: PathArg, project: str = "shot",
                     overwrite: bool = False) -> list[Path]:
    """Write a detection's stations as ``<out_dir>/<project><i>.pts`` (module docstring).

    Records the files in ``report.pts_files`` and, with ``overwrite``, removes older
    ``<project><i>.pts`` files beyond the new last station (``report.removed``).  Raises
    :class:`rigcal.errors.OutputExistsError` when a file exists and ``overwrite`` is False.
    """
    if report.dataset is None:
        raise DegenerateDataError(f"no image gave usable points of the pattern {report.pattern}: nothing to write")
    check_project(project)
    out_dir = Path(out_dir)
    _check_targets(out_dir, project, {}, overwrite)
    stale = existing_station_files(out_dir, project)
    report.pts_files = write_pts_folder(report.dataset, out_dir, project, comments=report.comments,
                                        overwrite=overwrite)
    written = {p.resolve() for p in report.pts_files}
    for p in stale:
        if p.resolve() not in written:
            p.unlink(missing_ok=True)
            report.removed.append(p)
    return report.pts_files
