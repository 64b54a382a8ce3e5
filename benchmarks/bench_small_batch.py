"""Small jobs are fast (issue 10, acceptance d): a 20-image detection with default options against
``--workers 1``, and against the local cluster the default used to start.

What is measured, on the first 20 bundled images (``rigcal/data/opencv_left_right``, 640x480,
chessboard 9x6), each figure the median over the repeats, the three ways timed in alternation so
that a slow spell of the machine falls on all of them:

1. in this process: ``rigcal.pipeline.detection.detect_images`` with default workers, with
   ``workers=1`` and with ``workers=<CPUs>`` (a local Dask cluster, started for the call), wall time
   of the call (cluster start-up and shut-down included), and the mode the default chose;
2. as the user runs it: the ``rigcal detect`` command as a new process (interpreter start, imports
   and all), default options, ``--workers 1`` and ``--workers <CPUs>``;
3. the other side of the rule: a large batch (the 26 bundled images 50 times over, through
   ``rigcal.pipeline.batch.run_batch`` and the detection task), default against ``workers=1``:
   the default must start a cluster there and gain (not in ``--quick``).

Run: ``.venv/bin/python benchmarks/bench_small_batch.py`` (``--quick`` for a smoke run, ``--out PATH``).
It rewrites its own block inside the "Detection" section of BENCHMARKS.md (between its markers, which
``bench_detect.py`` carries over when it rewrites the section) and leaves the rest.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Sequence

from rigcal.data import opencv_left_right_path
from rigcal.pipeline.batch import CLUSTER_STARTUP_S, available_cpus, run_batch
from rigcal.pipeline.detection import detect_images, resolve_pattern
from rigcal.pipeline.tasks import DetectTask, detect_task

ROOT = Path(__file__).resolve().parents[1]
START, END = "<!-- bench_small_batch:start -->", "<!-- bench_small_batch:end -->"
DETECT_END = "<!-- bench_detect:end -->"
PATTERN = "chessboard:9x6:30"
N_IMAGES = 20
GLOBS = {"left": "left*", "right": "right*"}


def images() -> list[Path]:
    ocv = opencv_left_right_path()
    half = N_IMAGES // 2                                     # 10 stereo pairs
    return sorted(ocv.glob("left*.jpg"))[:half] + sorted(ocv.glob("right*.jpg"))[:half]


def time_library(paths: Sequence[Path], workers: int | None) -> tuple[float, str]:
    """Seconds of one ``detect_images`` call (nothing written) and how its batch ran."""
    t = time.perf_counter()
    report = detect_images(list(paths), PATTERN, camera_globs=GLOBS, workers=workers, progress=False)
    dt = time.perf_counter() - t
    info = report.batch
    return dt, f"{info.mode} ({info.reason})"


def time_command(paths: Sequence[Path], workers: int | None) -> float:
    """Seconds of one ``rigcal detect`` process (writing its .pts files to a scratch folder)."""
    with tempfile.TemporaryDirectory() as tmp:
        args = [sys.executable, "-m", "rigcal.cli", "detect", *map(str, paths), "--pattern", PATTERN,
                "--out", str(Path(tmp) / "pts"), "--camera", "left=left*", "--camera", "right=right*"]
        if workers is not None:
            args += ["--workers", str(workers)]
        t = time.perf_counter()
        r = subprocess.run(args, capture_output=True, text=True, timeout=300)
        dt = time.perf_counter() - t
    if r.returncode != 0:
        raise RuntimeError(f"rigcal detect failed: {r.stderr.strip()}")
    return dt


def time_large(workers: int | None, repeat: int = 50) -> tuple[float, str, int]:
    """Seconds of a batch of the 26 bundled images ``repeat`` times over, how it ran, its size."""
    ocv = opencv_left_right_path()
    spec = resolve_pattern(PATTERN)
    tasks = [DetectTask(p, spec) for p in sorted(ocv.glob("*.jpg"))] * repeat
    t = time.perf_counter()
    info = run_batch(detect_task, tasks, workers=workers, progress=False).info
    return time.perf_counter() - t, f"{info.mode} ({info.reason}; {info.in_process_items} in this process)", len(tasks)


def run(quick: bool) -> str:
    repeats = 1 if quick else 7
    cpus = available_cpus()
    paths = images()
    ways = {"default": None, "workers=1": 1, f"workers={cpus}": cpus}
    if quick:                                                # a smoke run: no cluster of its own
        del ways[f"workers={cpus}"]
    time_library(paths, 1)                                   # warm-up: imports, disk cache
    lib: dict[str, list[float]] = {k: [] for k in ways}
    cmd: dict[str, list[float]] = {k: [] for k in ways}
    modes: dict[str, str] = {}
    for _ in range(repeats):
        for name, w in ways.items():
            dt, modes[name] = time_library(paths, w)
            lib[name].append(dt)
    for _ in range(repeats):
        for name, w in ways.items():
            cmd[name].append(time_command(paths, w))
    med = {k: statistics.median(v) for k, v in lib.items()}
    cmd_med = {k: statistics.median(v) for k, v in cmd.items()}
    flag = {"default": "(default options)", "workers=1": "`--workers 1`", f"workers={cpus}": f"`--workers {cpus}`"}
    rows = [f"| {name} | {modes[name]} | {med[name]:.3f} | {med[name] / med['workers=1']:.2f} | "
            f"{flag[name]} | {cmd_med[name]:.2f} | {cmd_med[name] / cmd_med['workers=1']:.2f} |" for name in ways]
    ok = med["default"] <= 1.05 * med["workers=1"] and cmd_med["default"] <= 1.05 * cmd_med["workers=1"]
    head = (f"### Small jobs: {N_IMAGES} images, default workers vs 1 worker (issue 10 d)\n\n"
            f"Generated {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC by `benchmarks/bench_small_batch.py`"
            f"{' (--quick: not acceptance figures)' if quick else ''}; machine: {platform.platform()}, {cpus} CPUs. "
            f"Median of {repeats} repeats, the three ways in alternation.\n\n"
            f"{N_IMAGES} bundled images (10 stereo pairs, 640x480, chessboard 9x6). Library: wall time of one "
            "`rigcal.pipeline.detection.detect_images` call (a cluster's start-up and shut-down included). "
            "Command: one `rigcal detect` process (interpreter start and imports included). By default a "
            "batch starts in this process and a local cluster takes the rest only when the work left, "
            "measured on the first items and scaled by file size, would save more than a cluster's start-up "
            f"(`CLUSTER_STARTUP_S` = {CLUSTER_STARTUP_S:g} s; measured here 0.7-0.8 s to start, 0.15 s to shut "
            f"down, plus the workers' imports). Acceptance: default not slower than 1 worker (within 5 %, "
            "timing noise: below the break-even the two run the same way): "
            f"**{'pass' if ok else 'FAIL'}**.\n\n")
    table = ["| workers | how the batch ran | library: s | / 1 worker | command | command: s | / 1 worker |",
             "| --- | --- | --- | --- | --- | --- | --- |"] + rows
    out = head + "\n".join(table) + "\n"
    if not quick:
        large: dict[str, list[float]] = {"default": [], "workers=1": []}
        how: dict[str, str] = {}
        n = 0
        for _ in range(3):
            for name, w in (("default", None), ("workers=1", 1)):
                dt, how[name], n = time_large(w)
                large[name].append(dt)
        lm = {k: statistics.median(v) for k, v in large.items()}
        out += (f"\nThe other side of the rule: {n} images (the 26 bundled ones 50 times over) through "
                "`run_batch` and the detection task, median of 3 (cluster start-up included):\n\n"
                "| workers | how the batch ran | s | / 1 worker |\n| --- | --- | --- | --- |\n"
                + "".join(f"| {k} | {how[k]} | {lm[k]:.2f} | {lm[k] / lm['workers=1']:.2f} |\n" for k in lm))
    return out


def write_block(path: Path, block: str) -> None:
    """Write ``block`` between this benchmark's markers, inside the Detection section (before its end
    marker) the first time; keep the rest of ``path``."""
    text = path.read_text(encoding="utf-8") if path.exists() else "# Benchmarks\n"
    full = f"{START}\n{block.rstrip()}\n{END}"
    a, b = text.find(START), text.find(END)
    if a >= 0 and b > a:
        text = text[:a] + full + text[b + len(END):]
    elif DETECT_END in text:
        text = text.replace(DETECT_END, f"\n{full}\n{DETECT_END}", 1)
    else:
        text = text.rstrip("\n") + "\n\n" + full + "\n"
    path.write_text(text, encoding="utf-8")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one repeat (smoke run)")
    ap.add_argument("--out", type=Path, default=None, help="Markdown file to update (default BENCHMARKS.md; "
                                                           "--quick only prints unless --out is given)")
    args = ap.parse_args(argv)
    block = run(args.quick)
    print(block)
    out = args.out or (None if args.quick else ROOT / "BENCHMARKS.md")
    if out is not None:
        write_block(out, block)
        print(f"wrote the small-jobs block of the Detection section of {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
