"""Speed of circle-grid detection against plain ``cv2.findCirclesGrid`` on the real 10x10 images.

Both run single-threaded (``cv2.setNumThreads(1)``) in this process, interleaved, the median over
repeats of the time for all images. The reference is ``cv2.imread`` + ``cv2.findCirclesGrid`` with
the permissive blob detector the ROS-Industrial dots need. Skipped where the shared data is absent
(``<repo>/../shared/data``, or the folder named by the environment variable RIGCAL_SHARED_DATA).

The bounds are regression guards, not the goal of issue 10 item 5 (no slower than OpenCV), which
rigcal does not reach: it runs OpenCV's own image decoding, blob detection and grid search (these
alone take about the reference's time) and then refines, orders and checks the dots
(:func:`rigcal.detect.circles.finish_grid`). Measured (2 cores, loaded machine): finish_grid
0.45-0.55x the reference's time (0.93x with the former per-dot Python loops), the whole
``detect_file`` 1.6-1.7x (2.1x before).
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from rigcal.detect import detect_file, load_image, parse_pattern
from rigcal.detect.circles import blob_detector, finish_grid
from rigcal.detect.image import to_float, to_uint8

pytestmark = [pytest.mark.slow, pytest.mark.timing]   # timing: run alone (make test runs them first, before the parallel part)

MAX_FINISH_RATIO = 0.75   # finish_grid (refine, order, check the dots) / OpenCV reference
MAX_TOTAL_RATIO = 2.5     # detect_file / OpenCV reference: catches e.g. needless extra detector attempts
REPEATS = 7


def _images() -> list[Path]:
    env = os.environ.get("RIGCAL_SHARED_DATA")
    root = Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "data"
    files = sorted((root / "ic_handeye_circlegrid_10x10" / "images").glob("*.png"))
    if not files:
        pytest.skip(f"real images {root}/ic_handeye_circlegrid_10x10/images/*.png not found "
                    f"(shared data absent; set RIGCAL_SHARED_DATA)")
    return files


def test_circle_grid_detection_time_against_opencv():
    files = _images()
    spec = parse_pattern("circles:10x10:25.4")
    p = cv2.SimpleBlobDetector_Params()
    p.minArea, p.maxArea = 25.0, 5000.0
    p.filterByConvexity = p.filterByInertia = p.filterByCircularity = False
    blobs = cv2.SimpleBlobDetector_create(p)
    images = [load_image(f) for f in files]
    g8, gf = [to_uint8(g) for g in images], [to_float(g) for g in images]
    size = (images[0].shape[1], images[0].shape[0])
    strict = blob_detector(True, True, size, spec.n_points)   # the attempt that finds these grids
    raw = []
    for g in g8:
        ok, centres = cv2.findCirclesGrid(g, (10, 10), flags=cv2.CALIB_CB_SYMMETRIC_GRID, blobDetector=strict)
        assert ok
        raw.append(centres.reshape(-1, 2).astype(np.float64))

    def opencv() -> None:
        for f in files:
            gray = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
            cv2.findCirclesGrid(gray, (10, 10), flags=cv2.CALIB_CB_SYMMETRIC_GRID, blobDetector=blobs)

    def finish() -> None:
        for a, b, r in zip(g8, gf, raw):
            assert not isinstance(finish_grid(a, b, r, spec, True, True, size), str)

    def whole() -> None:
        for f in files:
            assert detect_file(f, spec).n_points >= 99

    runs = {"opencv": opencv, "finish": finish, "whole": whole}
    times: dict[str, list[float]] = {k: [] for k in runs}
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        for _ in range(REPEATS):   # interleaved, so load changes on the machine hit all alike
            for name, run in runs.items():
                t = time.perf_counter()
                run()
                times[name].append(time.perf_counter() - t)
    finally:
        cv2.setNumThreads(threads)
    ms = {k: 1e3 * statistics.median(v) / len(files) for k, v in times.items()}
    said = f"ms/image: OpenCV {ms['opencv']:.1f}, rigcal finish_grid {ms['finish']:.1f}, detect_file {ms['whole']:.1f}"
    assert ms["finish"] <= MAX_FINISH_RATIO * ms["opencv"], said
    assert ms["whole"] <= MAX_TOTAL_RATIO * ms["opencv"], said
