"""The tracking job (``rigcal track``): frames of N cameras -> detections (Dask tasks) -> 3-D track.

Frames are a folder with one subfolder per camera name of the calibration, images named by frame
number (``000123.png``; any image extension).  Per-camera detection (:mod:`rigcal.detect.blobs`: a
ball or a bright spot) runs as tasks of :func:`rigcal.pipeline.batch.run_batch` — in this process, on
local worker processes (``workers``) or on a running Dask cluster (``scheduler``), the seed's "PC per
camera pair" — and comes back in frame order whatever ran it, so the output is the same with 1
worker, 2 workers or a cluster.  Fusion and filtering (:func:`rigcal.measure.tracking.track`) run in
the client.  A frame missing for a camera counts as "not detected" there and is reported.

Detections can also come from a CSV ``frame,camera,u,v`` (one row per detection).
"""

from __future__ import annotations

import copy
import dataclasses
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np
from numpy.typing import NDArray

from rigcal import geometry as geo
from rigcal.calib.stage1 import calibrate_stage1
from rigcal.detect.blobs import detect_ball, detect_spot
from rigcal.errors import FormatError, InputError, OutputExistsError
from rigcal.io.measurements import csv_rows
from rigcal.io.numbers import NumberError, parse_floats
from rigcal.io.textfile import write_texts_atomic
from rigcal.measure.tracking import TrackerOptions, TrackPoint, estimate_q, track
from rigcal.pipeline.batch import TaskFailure, run_batch
from rigcal.pipeline.images import group_images
from rigcal.result import Calibration
from rigcal.simulate import simulate_scene
from rigcal.simulate.track import PATHS, path_positions, render_ball

if TYPE_CHECKING:  # pragma: no cover
    from rigcal.io.pantilt import PanTiltObservations

Array = NDArray[np.float64]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".pgm")
TRACK_HEADER = ("frame", "t", "X", "Y", "Z", "vX", "vY", "vZ", "std_X", "std_Y", "std_Z", "rms_px", "cameras")


@dataclass
class TrackReport:
    """What the job saw: frames, per camera the frames missing and the frames without a detection,
    the detection time and frames per second of the whole job."""

    frames: list[int]
    missing: dict[str, list[int]] = field(default_factory=dict)
    undetected: dict[str, int] = field(default_factory=dict)
    failures: list[str] = field(default_factory=list)
    seconds: float = 0.0
    q: float | None = None              # the filter's process noise (units^2 / s^3)
    q_estimated: bool = False

    @property
    def fps(self) -> float:
        return len(self.frames) / self.seconds if self.seconds > 0 else float("inf")


def parse_target(spec: str) -> tuple[str, float | None]:
    """``ball``, ``ball:DIAMETER`` (target units; only used for its name) or ``spot``."""
    kind, _, arg = spec.strip().partition(":")
    kind = kind.lower()
    if kind not in ("ball", "spot"):
        raise InputError(f"unknown target {spec!r}: give ball:DIAMETER or spot", option="target")
    if kind == "spot" and arg:
        raise InputError(f"spot takes no size, got {spec!r}", option="target")
    d = None
    if arg:
        try:
            d = float(arg)
        except ValueError:
            raise InputError(f"ball:DIAMETER needs a number, got {arg!r}", option="target") from None
        if not d > 0:
            raise InputError(f"the ball's diameter must be > 0, got {arg!r}", option="target")
    return kind, d


def list_frames(folder: Path, camera_names: Sequence[str]) -> tuple[list[int], dict[tuple[int, int], Path],
                                                                    dict[str, list[int]]]:
    """Frame numbers (sorted union), ``(camera, frame) -> image``, and per camera the frames it lacks."""
    if not folder.is_dir():
        raise FormatError(folder, None, "no such folder")
    files: dict[tuple[int, int], Path] = {}
    for c, name in enumerate(camera_names):
        sub = folder / name
        if not sub.is_dir():
            raise FormatError(sub, None, f"no folder for camera {name!r} (one subfolder per camera name of the "
                                         f"calibration: {', '.join(camera_names)})")
        for p in sub.iterdir():
            if p.suffix.lower() in IMAGE_SUFFIXES and re.fullmatch(r"\d+", p.stem):
                files[(c, int(p.stem))] = p
    frames = sorted({f for _, f in files})
    if not frames:
        raise FormatError(folder, None, "no frame images (camera subfolders with images named 000123.png)")
    missing = {name: [f for f in frames if (c, f) not in files] for c, name in enumerate(camera_names)}
    return frames, files, {k: v for k, v in missing.items() if v}


def detect_item(item: tuple[str, str]) -> tuple[float, float] | None:
    """One image's target (a Dask task): ``item = (path, kind)``."""
    import cv2  # image reading

    path, kind = item
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise ValueError(f"{path}: not an image OpenCV can read")
    return detect_ball(img) if kind == "ball" else detect_spot(img)


def read_detections(path: Path, camera_names: Sequence[str]) -> tuple[list[int], Array]:
    """Frames and detections (F, C, 2) of a CSV ``frame,camera,u,v`` (NaN: not detected)."""
    index = {n: c for c, n in enumerate(camera_names)}
    rows = []
    for i, (frame, cam, u, v) in csv_rows(path, ("frame", "camera", "u", "v")):
        if not re.fullmatch(r"\d+", frame):
            raise FormatError(path, i, f"frame must be a whole number, got {frame!r}")
        if cam not in index:
            raise FormatError(path, i, f"unknown camera {cam!r}; the calibration's cameras are {', '.join(camera_names)}")
        try:
            uv = parse_floats([u, v])
        except NumberError as e:
            raise FormatError(path, i, f"{'uv'[e.index]}: {e.reason}") from None
        rows.append((int(frame), index[cam], uv, i))
    frames = sorted({r[0] for r in rows})
    pos = {f: k for k, f in enumerate(frames)}
    out = np.full((len(frames), len(camera_names), 2), np.nan)
    seen: dict[tuple[int, int], int] = {}
    for f, c, uv, line in rows:
        if (f, c) in seen:
            raise FormatError(path, line, f"frame {f}, camera {camera_names[c]!r} again (first at line {seen[(f, c)]})")
        seen[(f, c)] = line
        out[pos[f], c] = uv
    return frames, out


def detect_frames(cal: Calibration, folder: Path, kind: str, workers: int | None = None,
                  scheduler: str | None = None, progress: bool = True) -> tuple[list[int], Array, TrackReport]:
    """Detections (F, C, 2) of every frame image (module docstring) and the report."""
    t0 = time.perf_counter()
    frames, files, missing = list_frames(folder, cal.camera_names)
    keys = sorted(files, key=lambda k: (k[1], k[0]))
    result = run_batch(detect_item, [(str(files[k]), kind) for k in keys], scheduler=scheduler, workers=workers,
                       progress=progress, description="detecting")
    pos = {f: i for i, f in enumerate(frames)}
    uv = np.full((len(frames), len(cal.cameras), 2), np.nan)
    report = TrackReport(frames, missing)
    for (c, f), r in zip(keys, result.results):
        if isinstance(r, TaskFailure):
            report.failures.append(f"{files[(c, f)]}: {r.message}")
        elif r is not None:
            uv[pos[f], c] = r
    for c, name in enumerate(cal.camera_names):
        n = int(np.sum(~np.isfinite(uv[:, c, 0]))) - len(missing.get(name, []))
        if n:
            report.undetected[name] = n
    report.seconds = time.perf_counter() - t0
    return frames, uv, report


TARGET_KINDS = ("ball", "spot")
DETECTIONS_HEADER = ("frame", "camera", "u", "v")
DETECTIONS_FILE = "detections.csv"


@dataclass
class TargetDetectionReport:
    """What :func:`detect_targets` did: per camera the images and the detections, the failures."""

    camera_names: list[str]
    images: dict[str, int] = field(default_factory=dict)
    detected: dict[str, int] = field(default_factory=dict)
    failures: list[str] = field(default_factory=list)
    written: Path | None = None
    seconds: float = 0.0


def _frame_camera_images(paths: Sequence[Path], camera_globs: dict[str, str] | None
                         ) -> tuple[list[str], list[tuple[int, int, Path]]]:
    """Camera names and ``(frame, camera index, image)`` of the inputs: a frames folder (one subfolder per
    camera, images named by frame number, as ``rigcal track --frames``), or images grouped as for
    calibration (``--camera NAME=GLOB``, CalLab names, or one camera); the frame is the last number in
    the image's station name, else its position."""
    if camera_globs is None and len(paths) == 1 and paths[0].is_dir():
        subs = sorted(d for d in paths[0].iterdir() if d.is_dir())
        direct = [p for p in paths[0].iterdir() if p.suffix.lower() in IMAGE_SUFFIXES]
        if subs and not direct:
            names = [d.name for d in subs]
            frames, files, _ = list_frames(paths[0], names)
            return names, [(f, c, files[(c, f)]) for (c, f) in sorted(files, key=lambda k: (k[1], k[0]))]
    imgs = group_images(paths, camera_globs)
    items = []
    for k, (key, per_camera) in enumerate(imgs.stations):
        m = re.search(r"(\d+)(?!.*\d)", key)
        frame = int(m.group(1)) if m else k
        items += [(frame, c, p) for c, p in enumerate(per_camera) if p is not None]
    return list(imgs.camera_names), items


def detect_targets(paths: Sequence[Path], pattern: str, out: Path, camera_globs: dict[str, str] | None = None,
                   scheduler: str | None = None, workers: int | None = None, overwrite: bool = False,
                   progress: bool = True) -> TargetDetectionReport:
    """``rigcal detect --pattern ball[:D]|spot``: the target's sub-pixel centre in every image (Dask tasks,
    :func:`detect_item`), written to ``out/detections.csv`` (``frame,camera,u,v``, one row per detection,
    in frame then camera order): the ``--detections`` input of ``rigcal track``."""
    t0 = time.perf_counter()
    kind, _ = parse_target(pattern)
    target = out / DETECTIONS_FILE
    if target.exists() and not overwrite:
        raise OutputExistsError(target)
    names, items = _frame_camera_images([Path(p) for p in paths], camera_globs)
    seen: dict[tuple[int, int], Path] = {}
    for f, c, p in items:
        if (f, c) in seen:
            raise InputError(f"{p}: frame {f} of camera {names[c]} again (also {seen[(f, c)]}); name the images "
                             "by frame number")
        seen[(f, c)] = p
    result = run_batch(detect_item, [(str(p), kind) for _, _, p in items], scheduler=scheduler, workers=workers,
                       progress=progress, description=f"detecting the {kind}")
    report = TargetDetectionReport(names)
    rows = [",".join(DETECTIONS_HEADER)]
    for (f, c, p), r in zip(items, result.results):
        report.images[names[c]] = report.images.get(names[c], 0) + 1
        if isinstance(r, TaskFailure):
            report.failures.append(f"{p}: {r.message}")
        elif r is not None:
            report.detected[names[c]] = report.detected.get(names[c], 0) + 1
            rows.append(f"{f},{names[c]},{r[0]!r},{r[1]!r}")
    out.mkdir(parents=True, exist_ok=True)
    write_texts_atomic([(target, "\n".join(rows) + "\n")], overwrite=overwrite)
    report.written = target
    report.seconds = time.perf_counter() - t0
    return report


def detect_plan_spots(plan: "PanTiltObservations", folder: Path, scheduler: str | None = None,
                      workers: int | None = None, progress: bool = True) -> tuple["PanTiltObservations", list[str]]:
    """The laser spot of a pan-tilt plan's images (``rigcal pantilt detect``): ``folder`` holds one subfolder
    per camera, images named by the plan's config number (``000012.png``); each image's bright spot
    (:func:`rigcal.detect.blobs.detect_spot`, Dask tasks) becomes that row's ``u, v``.  Returns the rows
    with a detection and one line per row without (missing image, no spot, unreadable file)."""
    names = list(dict.fromkeys(plan.camera))
    _, files, _ = list_frames(folder, names)
    keys, rows, problems = [], [], []
    for i, (cfg, cam) in enumerate(zip(plan.config, plan.camera)):
        if not re.fullmatch(r"\d+", cfg):
            raise InputError(f"config {cfg!r} of the plan is no frame number: name the images by it")
        key = (names.index(cam), int(cfg))
        if key not in files:
            problems.append(f"config {cfg}, camera {cam}: no image")
            continue
        keys.append(key)
        rows.append(i)
    result = run_batch(detect_item, [(str(files[k]), "spot") for k in keys], scheduler=scheduler, workers=workers,
                       progress=progress, description="detecting the spot")
    keep = []
    out = copy.deepcopy(plan)
    for i, k, r in zip(rows, keys, result.results):
        if isinstance(r, TaskFailure):
            problems.append(f"{files[k]}: {r.message}")
        elif r is None:
            problems.append(f"{files[k]}: no bright spot")
        else:
            out.uv[i] = r
            keep.append(i)
    for attr in ("robot", "pan", "tilt", "uv"):
        setattr(out, attr, getattr(out, attr)[keep])
    for attr in ("config", "camera", "point"):
        setattr(out, attr, [getattr(out, attr)[i] for i in keep])
    return out, problems


def format_track(points: Sequence[TrackPoint]) -> str:
    """The track CSV: ``frame,t,X,Y,Z,vX,vY,vZ,std_X,std_Y,std_Z,rms_px,cameras`` (empty numbers where
    the track is lost; ``cameras`` the names used, ``+``-joined, empty for a prediction)."""
    def num(x: float) -> str:
        return repr(float(x)) if np.isfinite(x) else ""
    lines = [",".join(TRACK_HEADER)]
    for p in points:
        vals = [*p.X, *p.V, *p.std_X]
        lines.append(",".join([str(p.frame), repr(float(p.t)), *map(num, vals), num(p.rms_px), "+".join(p.cameras)]))
    return "\n".join(lines) + "\n"


def track_job(cal: Calibration, frames_dir: Path | None = None, detections: Path | None = None,
              target: str = "ball", options: TrackerOptions | None = None, workers: int | None = None,
              scheduler: str | None = None, progress: bool = True) -> tuple[list[TrackPoint], TrackReport]:
    """Frames (or a detections CSV) to a track (module docstring)."""
    if (frames_dir is None) == (detections is None):
        raise InputError("give the frames folder or a detections CSV (one of them)")
    kind, _ = parse_target(target)
    t0 = time.perf_counter()
    if frames_dir is not None:
        frames, uv, report = detect_frames(cal, frames_dir, kind, workers, scheduler, progress)
    else:
        frames, uv = read_detections(detections, cal.camera_names)
        report = TrackReport(frames)
    options = options or TrackerOptions()
    if options.q is None:
        options = dataclasses.replace(options, q=estimate_q(cal, frames, uv, options))
        report.q_estimated = True
    report.q = options.q
    points = track(cal, frames, uv, options)
    report.seconds = time.perf_counter() - t0
    return points, report


def write_track_scene(out: Path, n_cameras: int = 4, n_frames: int = 1000, path: str = "helix", fps: float = 30.0,
                      diameter: float = 10.0, seed: int = 0, overwrite: bool = False) -> dict[str, Path]:
    """A simulated tracking scene (``rigcal simulate --track``): the rig simulated and calibrated
    (Stage 1 on a simulated board scene, 640 x 480 cameras), a ball of ``diameter`` on ``path``
    rendered with the true cameras into ``out/frames/<camera>/<frame>.png``, ``out/calibration.json``
    and the true path ``out/path.csv`` (``frame,t,X,Y,Z,vX,vY,vZ``, rig frame cam0)."""
    import cv2  # image writing

    if path not in PATHS:
        raise InputError(f"unknown path {path!r}; the paths are {', '.join(PATHS)}", option="path")
    if not (2 <= n_cameras <= 16 and 1 <= n_frames <= 1_000_000 and fps > 0 and diameter > 0):
        raise InputError("a tracking scene needs 2..16 cameras, 1..1000000 frames, fps > 0 and a diameter > 0")
    calib_path, path_csv, frames_dir = out / "calibration.json", out / "path.csv", out / "frames"
    for p in (calib_path, path_csv):
        if p.exists() and not overwrite:
            raise InputError(f"{p} exists (overwrite to replace it)", option="overwrite")
    data, truth = simulate_scene(n_stations=12, n_cameras=n_cameras, image_size=(640, 480), pixel_sigma=0.2,
                                 seed=seed)
    data.camera_names = [f"cam{c}" for c in range(n_cameras)]
    cal = calibrate_stage1(data)
    seen = [T for T in truth.T_cam0_object if T is not None]
    centre = np.mean(np.stack(seen)[:, :3, 3], axis=0) + [0.0, 0.0, 30.0]
    P, V = path_positions(path, n_frames, fps, centre, 0.12 * float(centre[2]))
    rng = np.random.default_rng(seed + 1)
    out.mkdir(parents=True, exist_ok=True)
    for name in cal.camera_names:
        (frames_dir / name).mkdir(parents=True, exist_ok=True)
    for f in range(n_frames):
        for cam, T, name in zip(truth.cameras, truth.T_cam_cam0, cal.camera_names):
            C = geo.transform_points(T, P[f][None])[0]
            cv2.imwrite(str(frames_dir / name / f"{f:06d}.png"), render_ball(cam, C, diameter / 2, rng=rng))
    cal.save_json(calib_path, overwrite=overwrite)
    lines = ["frame,t,X,Y,Z,vX,vY,vZ"] + [",".join([str(f), repr(f / fps), *map(repr, P[f].tolist()),
                                                     *map(repr, V[f].tolist())]) for f in range(n_frames)]
    path_csv.write_text("\n".join(lines) + "\n")
    return {"calibration": calib_path, "path": path_csv, "frames": frames_dir}
