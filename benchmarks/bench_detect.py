"""Detection throughput: rigcal against plain OpenCV, and 1 worker against all workers.

What is measured, on the real image sets (the bundled OpenCV chessboard pairs; the ROS-Industrial
circle grid and ChArUco sets from ../shared/data when present):

1. Per image, in this process, single-threaded OpenCV (``cv2.setNumThreads(1)``):
   * rigcal: ``rigcal.detect.detect_file`` (read, detect, subpixel refinement), and
   * plain OpenCV on the same files: ``cv2.imread`` + ``cv2.findChessboardCorners`` +
     ``cv2.cornerSubPix`` (11x11) for the chessboard; ``cv2.findCirclesGrid`` for the circle grid;
     ``cv2.aruco.CharucoDetector.detectBoard`` for ChArUco;
   with the number of images each detects and the median time per image over the repeats.
2. Fan-out: the same detection over a batch (the image list repeated so that a run lasts long
   enough to time) with ``rigcal.pipeline.batch.run_batch``: 1 worker (in this process, as rigcal runs it)
   and every core (a Dask LocalCluster of worker processes).  Images per second are counted from the
   first submission to the last result; the cluster's start-up is reported on its own.

3. Corner accuracy (``--accuracy`` runs only this part): corner error against the truth on rendered
   chessboards (:func:`rigcal.detect.render.render_board_views`: a 1280x960 camera with strong
   barrel distortion, a 13x12-corner board tilted up to 29 degrees, 8-bit, noise 2 grey levels) at
   two blur levels, rigcal (``detect_pattern``) against each OpenCV recipe on the same images:
   ``findChessboardCorners`` + ``cornerSubPix`` with winSize 5x5 and 11x11, and
   ``findChessboardCornersSB`` with CALIB_CB_ACCURACY. OpenCV's points are matched to the nearest
   true corner (its id order may be the reverse of rigcal's).

Run: ``.venv/bin/python benchmarks/bench_detect.py`` (``--quick`` for a smoke run, ``--out PATH``).
It rewrites the "Detection" and "Corner accuracy" sections of BENCHMARKS.md between their markers
and leaves the rest.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import functools
import os
import platform
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import cv2
import numpy as np

from rigcal.data import opencv_left_right_path
from rigcal.detect import detect_file, parse_pattern
from rigcal.pipeline.batch import WORKER_CONFIG, available_cpus, run_batch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sections import write_section as _write_section  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("RIGCAL_SHARED_DATA", ROOT.parent / "shared" / "data"))
START, END = "<!-- bench_detect:start -->", "<!-- bench_detect:end -->"
ACC_START, ACC_END = "<!-- bench_detect_accuracy:start -->", "<!-- bench_detect_accuracy:end -->"
ACC_PATTERN = "chessboard:13x12:20"
ACC_SIZE = (1280, 960)
ACC_K = np.array([[1000.0, 0.0, 639.5], [0.0, 1000.0, 479.5], [0.0, 0.0, 1.0]])
ACC_LENS = {"k1": -0.25, "k2": 0.08, "p1": 0.001, "p2": -0.0005}
ACC_BLURS = (0.7, 1.5)
ACC_NOISE_GREY = 2.0
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.01)


@dataclass
class ImageSetCase:
    name: str
    pattern: str
    images: list[Path]
    plain: Callable[[Path], bool]        # plain OpenCV detection of one file: found?


def _plain_chessboard(cols: int, rows: int) -> Callable[[Path], bool]:
    def run(path: Path) -> bool:
        gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        ok, corners = cv2.findChessboardCorners(gray, (cols, rows))
        if ok:
            cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1),
                             (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.01))
        return bool(ok)
    return run


def _plain_circles(cols: int, rows: int) -> Callable[[Path], bool]:
    params = cv2.SimpleBlobDetector_Params()
    params.minArea, params.maxArea = 25, 5000
    params.filterByConvexity = params.filterByInertia = params.filterByCircularity = False
    blobs = cv2.SimpleBlobDetector_create(params)

    def run(path: Path) -> bool:
        gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        ok, _ = cv2.findCirclesGrid(gray, (cols, rows), flags=cv2.CALIB_CB_SYMMETRIC_GRID, blobDetector=blobs)
        return bool(ok)
    return run


def _plain_charuco(cols: int, rows: int, square: float, marker: float, dictionary: str) -> Callable[[Path], bool]:
    board = cv2.aruco.CharucoBoard((cols, rows), square, marker,
                                   cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)))
    detector = cv2.aruco.CharucoDetector(board)

    def run(path: Path) -> bool:
        gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        corners, ids, _, _ = detector.detectBoard(gray)
        return ids is not None and len(ids) >= 4
    return run


def cases() -> list[ImageSetCase]:
    """The image sets present here: always the bundled chessboards, the others when ../shared is there."""
    ocv = opencv_left_right_path()
    out = [ImageSetCase("opencv_left_right (640x480, chessboard 9x6)", "chessboard:9x6:30",
                        sorted(ocv.glob("left*.jpg")) + sorted(ocv.glob("right*.jpg")), _plain_chessboard(9, 6))]
    circles = SHARED / "ic_handeye_circlegrid_10x10" / "images"
    if circles.is_dir():
        out.append(ImageSetCase("ic_handeye_circlegrid_10x10 (640x480, 10x10 dots)", "circles:10x10:25.4",
                                sorted(circles.glob("*.png")), _plain_circles(10, 10)))
    charuco = SHARED / "ic_handeye_charuco_static_cam" / "images"
    if charuco.is_dir():
        out.append(ImageSetCase("ic_handeye_charuco_static_cam (1600x1200, ChArUco 5x7)",
                                "charuco:5x7:36.195:18.256:DICT_6X6_250", sorted(charuco.glob("*.png")),
                                _plain_charuco(5, 7, 36.195, 18.256, "DICT_6X6_250")))
    return out


def median_per_image(fn: Callable[[Path], object], images: Sequence[Path], repeats: int) -> tuple[float, list]:
    """Median over repeats of the mean time per image, and the results of the last repeat."""
    times, results = [], []
    fn(images[0])                                        # warm-up (imports, first allocations)
    for _ in range(repeats):
        t = time.perf_counter()
        results = [fn(p) for p in images]
        times.append((time.perf_counter() - t) / len(images))
    return statistics.median(times), results


def _found(detection) -> bool:
    return getattr(detection, "found", False)


def _warm_worker() -> None:
    """Import what a detection task needs and make OpenCV single-threaded (runs on each worker)."""
    import cv2 as _cv2

    import rigcal.detect  # noqa: F401
    _cv2.setNumThreads(1)


def scaling(pattern: str, images: Sequence[Path], workers: int, repeats: int, cold: bool = True
            ) -> tuple[float, float, float, float]:
    """Images/s of 1 worker and of ``workers`` in steady state, the cold rate, and the cluster start-up.

    Steady state: 1 worker runs in this process; ``workers`` is a LocalCluster started once and warmed
    up (imports, a few images per worker) whose scheduler address the timed batches go to.  The two
    are timed in alternation, one batch each per round, so that a slow spell of the machine falls on
    both (medians over the rounds).  Cold: one ``run_batch(workers=...)`` from nothing (start-up, worker
    imports and all), as a user's single ``rigcal detect`` call sees it.
    """
    import dask
    from distributed import Client, LocalCluster

    spec = parse_pattern(pattern)
    func = functools.partial(detect_file, spec=spec)
    for p in images[: 2 * workers]:
        func(p)                                    # warm up this process too
    t = time.perf_counter()
    cold_run = run_batch(func, list(images), workers=workers, progress=False) if cold else None
    cold_rate = len(images) / (time.perf_counter() - t) if cold else float("nan")
    with dask.config.set(WORKER_CONFIG):       # the same worker settings as rigcal's own local cluster
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=50)
    one, many = [], []
    with cluster, Client(cluster) as client:
        client.run(_warm_worker)
        run_batch(func, list(images[: 4 * workers]), scheduler=cluster.scheduler_address, progress=False)
        for _ in range(repeats):
            res = run_batch(func, list(images), workers=1, progress=False)
            one.append(len(images) / res.info.run_s)
            res = run_batch(func, list(images), scheduler=cluster.scheduler_address, progress=False)
            many.append(len(images) / res.info.run_s)
    return (statistics.median(one), statistics.median(many), cold_rate,
            cold_run.info.startup_s if cold_run is not None else float("nan"))


def _detect_all(args: tuple[str, list[Path]]) -> float:
    """Seconds to detect every image of a list in this (pool) process, after one warm-up image."""
    pattern, paths = args
    cv2.setNumThreads(1)
    spec = parse_pattern(pattern)
    detect_file(paths[0], spec)
    t = time.perf_counter()
    for p in paths:
        detect_file(p, spec)
    return time.perf_counter() - t


def process_ceiling(pattern: str, images: Sequence[Path], workers: int, repeats: int) -> float:
    """The machine's own limit: speed-up of ``workers`` plain processes (no Dask) over one, each taking an
    equal share of the images, timed inside the processes (median over repeats)."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    ratios = []
    for _ in range(repeats):
        with ctx.Pool(1) as pool:
            t1 = pool.map(_detect_all, [(pattern, list(images))])[0]
        with ctx.Pool(workers) as pool:
            shares = [(pattern, list(images[k::workers])) for k in range(workers)]
            tn = max(pool.map(_detect_all, shares))
        ratios.append(t1 / tn)
    return statistics.median(ratios)


def fmt(x: float, digits: int = 3) -> str:
    return f"{x:.{digits}g}"


def run(quick: bool) -> str:
    cv2.setNumThreads(1)
    repeats = 1 if quick else 7
    cpus = available_cpus()
    rows_single, rows_scale = [], []
    for k, case in enumerate(cases()):
        images = case.images[:4] if quick else case.images
        spec = parse_pattern(case.pattern)
        t_rig, dets = median_per_image(lambda p: detect_file(p, spec), images, repeats)
        t_cv, oks = median_per_image(case.plain, images, repeats)
        rows_single.append([case.name, str(len(images)), str(sum(map(_found, dets))), str(sum(oks)),
                            fmt(1e3 * t_rig), fmt(1e3 * t_cv), fmt(t_rig / t_cv)])
        # a batch of at least 240 images and about 4 s of one worker's work, so that the fixed costs of a
        # batch (the first task's latency, the last chunk's imbalance) stay a few per cent of it
        reps = max(int(np.ceil(240 / len(images))), int(np.ceil(4.0 / (t_rig * len(images)))))
        batch = list(images) * (1 if quick else reps)
        if quick and k > 0:
            continue                       # a smoke run starts the clusters for the first image set only
        r1, rn, cold_rate, start = scaling(case.pattern, batch, cpus, repeats, cold=not quick)
        ceiling = float("nan") if quick else process_ceiling(case.pattern, batch, cpus, repeats)
        rows_scale.append([case.name, str(len(batch)), fmt(r1), fmt(rn), fmt(rn / r1), fmt(ceiling),
                           fmt(cold_rate), fmt(start)])
    head = (f"## Detection: rigcal vs OpenCV, 1 vs {cpus} workers\n\n"
            f"Generated {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC by `benchmarks/bench_detect.py`"
            f"{' (--quick: not acceptance figures)' if quick else ''}; machine: {platform.platform()}, "
            f"{cpus} CPUs, OpenCV {cv2.__version__}, numpy {np.__version__}. Median of {repeats} repeats.\n")
    t1 = ["| image set | images | rigcal detected | OpenCV detected | rigcal ms/image | OpenCV ms/image | rigcal / OpenCV time |",
          "| --- | --- | --- | --- | --- | --- | --- |"] + ["| " + " | ".join(r) + " |" for r in rows_single]
    t2 = [f"| image set | batch (images) | 1 worker: images/s | {cpus} workers: images/s | speed-up | "
          f"speed-up of {cpus} plain processes (no Dask) | {cpus} workers, cold (start-up included): images/s | "
          "cluster start-up (s) |",
          "| --- | --- | --- | --- | --- | --- | --- | --- |"] + ["| " + " | ".join(r) + " |" for r in rows_scale]
    body = (head + "\n### Per image, one process, single-threaded OpenCV\n\nrigcal = `detect_file` (read + detect + "
            "subpixel refinement); OpenCV = imread + findChessboardCorners + cornerSubPix 11x11 (chessboard), "
            "findCirclesGrid with a permissive blob detector (circle grid), CharucoDetector.detectBoard (ChArUco).\n\n"
            + "\n".join(t1) + "\n\n### Fan-out over Dask\n\n1 worker runs in this process (what rigcal does with one "
            "worker); more workers are a LocalCluster of processes, one thread each, started once and warmed up "
            "(imports, one image each) before the timed batches. Images per second from the first submission "
            "to the last result. The cold column is one `run_batch` from nothing (cluster start-up and the "
            "workers' imports included), as a single `rigcal detect` call sees it. The plain-process column is "
            "what this machine gives any two processes on the same images (multiprocessing, no Dask, timed "
            "inside the processes): the ceiling for the Dask figure. Acceptance (issue 3 e): speed-up >= 1.7 "
            "on 2 cores.\n\n" + "\n".join(t2) + "\n")
    return body


def corner_recipes(cols: int, rows: int) -> dict[str, Callable[[np.ndarray], np.ndarray | None]]:
    """The OpenCV recipes of the accuracy table: image -> (n, 2) corners or None."""
    def classic(win: int) -> Callable[[np.ndarray], np.ndarray | None]:
        def run(img: np.ndarray) -> np.ndarray | None:
            ok, c = cv2.findChessboardCorners(img, (cols, rows), cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
            if not ok:
                return None
            return cv2.cornerSubPix(img, c, (win, win), (-1, -1), _SUBPIX_CRITERIA).reshape(-1, 2).astype(float)
        return run

    def sb(img: np.ndarray) -> np.ndarray | None:
        ok, c = cv2.findChessboardCornersSB(img, (cols, rows), cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_EXHAUSTIVE
                                            | cv2.CALIB_CB_NORMALIZE_IMAGE)
        return c.reshape(-1, 2).astype(float) if ok else None
    return {"findChessboardCorners + cornerSubPix 5x5": classic(5),
            "findChessboardCorners + cornerSubPix 11x11": classic(11),
            "findChessboardCornersSB (ACCURACY)": sb}


def corner_errors(views: Sequence[tuple[np.ndarray, np.ndarray]], pattern: str = ACC_PATTERN
                  ) -> dict[str, tuple[np.ndarray, int]]:
    """Per method: (errors (px) of every corner it reports, over all views; corners expected)."""
    from scipy.spatial import cKDTree

    from rigcal.detect import detect_pattern

    spec = parse_pattern(pattern)
    out: dict[str, tuple[list, int]] = {}
    n_expected = spec.n_points * len(views)
    for name, fn in [("rigcal detect_pattern", None)] + list(corner_recipes(spec.cols, spec.rows).items()):
        errs = []
        for img, truth in views:
            if fn is None:
                d = detect_pattern(img, spec)
                errs.append(np.linalg.norm(d.image_points - truth[d.point_ids], axis=1))
            else:
                c = fn(img)
                if c is not None:
                    errs.append(cKDTree(truth).query(c)[0])
        out[name] = (np.concatenate(errs) if errs else np.zeros(0), n_expected)
    return out


def accuracy_views(blur: float, n_views: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    from rigcal.detect.render import render_board_views
    return render_board_views(parse_pattern(ACC_PATTERN), ACC_SIZE, ACC_K, ACC_LENS, n_views, blur,
                              ACC_NOISE_GREY, seed=seed)


def run_accuracy(quick: bool) -> str:
    n_views = 1 if quick else 8
    rows = []
    for blur in (ACC_BLURS[:1] if quick else ACC_BLURS):           # a smoke run: one blur level
        errs = corner_errors(accuracy_views(blur, n_views))
        best_cv = min(np.sqrt(np.mean(e ** 2)) for k, (e, _) in errs.items() if k != "rigcal detect_pattern" and len(e))
        for name, (e, n) in errs.items():
            rms = float(np.sqrt(np.mean(e ** 2))) if len(e) else float("nan")
            rows.append([fmt(blur, 2), name, f"{len(e)} / {n}", f"{rms:.4f}", f"{np.median(e):.4f}" if len(e) else "-",
                         f"{e.max():.3f}" if len(e) else "-", fmt(rms / best_cv)])
    head = (f"## Corner accuracy: rigcal vs OpenCV on rendered truth\n\n"
            f"Generated {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC by `benchmarks/bench_detect.py --accuracy`"
            f"{' (--quick: not acceptance figures)' if quick else ''}; OpenCV {cv2.__version__}. {n_views} views per blur "
            f"level of a {ACC_PATTERN.split(':')[1]}-corner chessboard rendered by `rigcal.detect.render.render_board_views`: "
            f"{ACC_SIZE[0]}x{ACC_SIZE[1]}, f = {ACC_K[0, 0]:g} px, lens {ACC_LENS}, supersampled box-filter pixels, "
            f"Gaussian blur, noise {ACC_NOISE_GREY:g} grey levels, 8-bit. Error = distance to the true corner (px). "
            "Acceptance (issue 10 a): rigcal's RMS <= the best OpenCV recipe's at both blur levels, no rigcal corner "
            "beyond 0.5 px.\n")
    table = ["| blur (px) | method | corners | RMS error (px) | median (px) | max (px) | RMS / best OpenCV RMS |",
             "| --- | --- | --- | --- | --- | --- | --- |"] + ["| " + " | ".join(r) + " |" for r in rows]
    return head + "\n" + "\n".join(table) + "\n"


def write_section(path: Path, section: str) -> None:
    """This benchmark's section of ``path`` (see :func:`sections.write_section`), carrying over the
    small-jobs block that ``bench_small_batch.py`` keeps inside it."""
    inner_start, inner_end = "<!-- bench_small_batch:start -->", "<!-- bench_small_batch:end -->"
    text = path.read_text(encoding="utf-8") if path.exists() else ""
    a, b = text.find(inner_start), text.find(inner_end)
    if a >= 0 and b > a and inner_start not in section:
        section = section.rstrip() + "\n\n" + text[a:b + len(inner_end)] + "\n"
    _write_section(path, section, START, END)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a few images, one repeat (smoke run)")
    ap.add_argument("--accuracy", action="store_true", help="only the corner-accuracy section")
    ap.add_argument("--out", type=Path, default=None, help="Markdown file to update (default BENCHMARKS.md; "
                                                           "--quick only prints unless --out is given)")
    args = ap.parse_args(argv)
    out = args.out or (None if args.quick else ROOT / "BENCHMARKS.md")
    if not args.accuracy:
        section = run(args.quick)
        print(section)
        if out is not None:
            write_section(out, section)
            print(f"wrote the Detection section of {out}", file=sys.stderr)
    accuracy = run_accuracy(args.quick)
    print(accuracy)
    if out is not None:
        _write_section(out, accuracy, ACC_START, ACC_END)
        print(f"wrote the Corner accuracy section of {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
