"""The refinement job: sub-pixel refinement of the points of existing ``.pts`` files.

:func:`refine_pts` reads ``.pts`` files, finds the image of each camera block by the grouping rules
of :mod:`rigcal.pipeline.images`, refines the block's image points against that image
(:func:`rigcal.detect.refine_points`, in parallel over the views) and writes the files with the
refined points, under the same names, into ``out_dir``; everything else (labels, object points,
point ids, world->TCP, header comments) is kept.  It reports per camera the mean and the largest
shift of the points in pixels.

Station matching: a file written by ``rigcal detect`` records its station key
(``# rigcal station: 7``) and is matched to the image station with that key; any other file is
matched by position (the i-th file in natural order to the i-th image station).  Camera block c is
matched to camera c of the image set.  A view whose image is missing, unreadable, of a different size
than the file records, or whose refinement fails keeps its points unchanged and is reported (one
line); a file that matches no image station, or a different number of cameras, is an error.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from rigcal.dataset import Station, View
from rigcal.errors import InputError, OutputExistsError
from rigcal.io.pts import PtsFile, camera_names_from_labels, find_pts_files, format_pts, read_pts_file
from rigcal.io.textfile import write_texts_atomic
from rigcal.pipeline import tasks as detect_tasks
from rigcal.pipeline.batch import BatchInfo, TaskFailure, run_batch
from rigcal.pipeline.detection import PATTERN_COMMENT, STATION_COMMENT, resolve_pattern
from rigcal.pipeline.images import ImageSet, group_images
from rigcal.pipeline.tasks import RefinedView, RefineTask, refine_task

PathArg = str | PathLike[str]

#: what ``kind`` may say (the point kind to refine), and the pattern kind it stands for
KINDS = {"corners": "chessboard", "circles": "circles"}


@dataclass
class ViewShift:
    """The refinement of one view: how far its points moved (pixels), or why it was not refined."""

    pts_file: Path
    camera: str
    image: Path | None
    n_points: int
    mean_shift: float = float("nan")
    max_shift: float = float("nan")
    problem: str | None = None

    def line(self) -> str:
        """``"<image>: <problem>"`` (just the problem when it names the image already)."""
        where = str(self.image if self.image is not None else self.pts_file)
        return str(self.problem) if where in str(self.problem) else f"{where}: {self.problem}"


@dataclass
class CameraShift:
    name: str
    views: int              # views refined
    points: int             # points refined
    mean_shift: float       # over all refined points of the camera
    max_shift: float


@dataclass
class RefineReport:
    """The outcome of :func:`refine_pts`."""

    camera_names: list[str]
    views: list[ViewShift]
    written: list[Path] = field(default_factory=list)
    batch: BatchInfo | None = None
    _shifts: dict[str, list[np.ndarray]] = field(default_factory=dict, repr=False)

    def problems(self) -> list[str]:
        return [v.line() for v in self.views if v.problem is not None]

    def camera_summary(self) -> list[CameraShift]:
        out = []
        for name in self.camera_names:
            d = np.concatenate(self._shifts.get(name, [])) if self._shifts.get(name) else np.zeros(0)
            n_views = sum(1 for v in self.views if v.camera == name and v.problem is None and v.n_points)
            out.append(CameraShift(name, n_views, len(d), float(d.mean()) if d.size else float("nan"),
                                   float(d.max()) if d.size else float("nan")))
        return out


def _header_value(comments: Sequence[str], prefix: str) -> str | None:
    for c in comments:
        if c.strip().lower().startswith(prefix):
            return c.strip()[len(prefix):].strip()
    return None


def _match_stations(files: list[Path], pts: list[PtsFile], images: ImageSet) -> list[int]:
    """Image-station index of every file (by recorded key, else by position)."""
    out = []
    for k, (f, p) in enumerate(zip(files, pts)):
        if len(p.station.views) != images.n_cameras:
            raise InputError(f"{f}: {len(p.station.views)} cameras, but the images give {images.n_cameras} "
                             f"({', '.join(images.camera_names)})")
        key = _header_value(p.comments, STATION_COMMENT)
        s = images.station_index(key) if key is not None else (k if k < images.n_stations else None)
        if s is None:
            what = f"station {key}" if key is not None else f"file {k + 1} of {len(files)}"
            raise InputError(f"{f}: no images for {what} (the images give stations "
                             f"{', '.join(k for k, _ in images.stations[:8])}{', ...' if images.n_stations > 8 else ''})")
        out.append(s)
    return out


def spec_for_kind(kind: str) -> Any:
    """A pattern of the kind ``"corners"`` (chessboard / ChArUco corners) or ``"circles"``
    (circle centres); refinement uses only the kind, so the grid and pitch are placeholders."""
    if kind not in KINDS:
        raise InputError(f"unknown point kind {kind!r}; the kinds are {', '.join(KINDS)}", option="kind")
    spec_class = detect_tasks.detector().PatternSpec
    return spec_class(KINDS[kind], 3, 3, 1.0)


def spec_for_refinement(spec: Any, kind: str | None, pts: Sequence[PtsFile]) -> Any:
    """The pattern to refine for: ``spec``, else one of ``kind``, else the pattern the files record."""
    if spec is not None:
        return resolve_pattern(spec)
    if kind is not None:
        return spec_for_kind(kind)
    recorded = {_header_value(p.comments, PATTERN_COMMENT) for p in pts} - {None}
    if len(recorded) == 1:
        return resolve_pattern(recorded.pop())
    if len(recorded) > 1:
        raise InputError(f"the .pts files record different patterns ({', '.join(sorted(recorded))}): the pattern "
                         "to refine for must be given", option="pattern")
    raise InputError("the .pts files do not record their pattern: the pattern (or the point kind) to refine for "
                     "must be given", option="pattern")


def refine_pts(pts_paths: Sequence[PathArg], image_paths: Sequence[PathArg], out_dir: PathArg,
               spec: Any = None, kind: str | None = None, camera_globs: Mapping[str, str] | None = None,
               window: int | None = None, scheduler: str | None = None, workers: int | None = None,
               overwrite: bool = False, progress: bool = True, dashboard: bool = False) -> RefineReport:
    """Refine the points of ``.pts`` files against their images; write them to ``out_dir``.

    See the module docstring.  Raises :class:`rigcal.io.FormatError` for malformed ``.pts`` files,
    ValueError for input that does not fit together, FileExistsError when an output exists and
    ``overwrite`` is False (nothing is written then).
    """
    files = find_pts_files(list(pts_paths))
    pts = [read_pts_file(f) for f in files]
    images = group_images(list(image_paths), camera_globs)
    match = _match_stations(files, pts, images)
    spec = spec_for_refinement(spec, kind, pts)
    out_dir = Path(out_dir)
    targets = [out_dir / f.name for f in files]
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"{out_dir} is not a folder")
    if not overwrite:
        clash = [t for t in targets if t.exists()]
        if clash:
            raise OutputExistsError(clash[0])

    names = camera_names_from_labels(pts[0].labels)
    views: dict[tuple[int, int], ViewShift] = {}
    tasks: list[tuple[int, int, RefineTask]] = []
    for k, (f, p, s) in enumerate(zip(files, pts, match)):
        for c, view in enumerate(p.station.views):
            image = images.stations[s][1][c]
            vs = views[(k, c)] = ViewShift(f, names[c], image, view.n_points)
            if view.n_points == 0:
                continue
            if image is None:
                vs.problem = f"camera {names[c]} has no image for this station; points kept"
                continue
            tasks.append((k, c, RefineTask(image, view.image_points, view.image_size, spec, window,
                                           view.object_points)))
    batch = run_batch(refine_task, [t for _, _, t in tasks], scheduler, workers, progress, description="refining",
                      dashboard=dashboard)

    report = RefineReport(names, list(views.values()), batch=batch.info)
    new_views: dict[tuple[int, int], np.ndarray] = {}
    for (k, c, task), result in zip(tasks, batch.results):
        vs = views[(k, c)]
        if isinstance(result, TaskFailure):
            result = RefinedView(task.path, None, f"refinement failed: {result.message}")
        if result.image_points is None:
            vs.problem = f"{result.problem}; points kept"
            continue
        shift = np.linalg.norm(result.image_points - task.image_points, axis=1)
        vs.mean_shift, vs.max_shift = float(shift.mean()), float(shift.max())
        report._shifts.setdefault(names[c], []).append(shift)
        new_views[(k, c)] = result.image_points

    texts = []
    for k, (f, p) in enumerate(zip(files, pts)):
        station = p.station
        refined = [View(v.object_points, new_views.get((k, c), v.image_points), v.image_size, v.point_ids)
                   for c, v in enumerate(station.views)]
        out = Station(views=refined, T_world_tcp=station.T_world_tcp, name=station.name)
        texts.append((targets[k], format_pts(out, p.labels, p.magic, p.comments)))
    out_dir.mkdir(parents=True, exist_ok=True)
    report.written = write_texts_atomic(texts, overwrite)
    return report
