"""Whole-process speed and scale of ``rigcal calibrate`` (issue 12): what a user times, not the solver alone.

Three sections of BENCHMARKS.md (markers ``bench_process``, ``bench_scale``, ``bench_inprocess``), written by
``benchmarks/bench_stage1.py --process`` (or this script directly):

* **Whole process.** Simulated single-camera scenes of N views (12 x 9 board, 1920 x 1200 pixels, a lens
  with radial 3rd/5th/7th order and decentering distortion, sigma = 0.3 px), written as CalLab ``.pts``
  files. Timed as processes, from start to exit: ``rigcal calibrate DIR --distortion
  radial3,radial5,radial7,decentering2 --out result.json`` (default options: outlier rejection on);
  ``benchmarks/opencv_process.py`` (reads the same files with a minimal numpy reader, runs
  ``cv2.calibrateCamera`` with the same lens model, OpenCV's k1, k2, p1, p2, k3, and writes K, D);
  ``mrcal-calibrate-cameras`` on the same corners (``LENSMODEL_OPENCV5``) where the Debian ``mrcal``
  package is installed. Median of interleaved rounds (one run of each tool per round); peak resident
  memory of each process (``wait4``).
* **Scale.** In a child process per configuration: one camera with N views, and rigs of C cameras x
  500 stations; the time of one LM iteration's work (linearise, normal equations, damped Schur solve,
  retract, residuals; median of 3), per observation, and the process's peak memory.

Run: ``.venv/bin/python benchmarks/bench_stage1.py --process`` (``--quick`` for a smoke run).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Sequence

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from sections import write_section  # noqa: E402

PROCESS_START, PROCESS_END = "<!-- bench_process:start -->", "<!-- bench_process:end -->"
SCALE_START, SCALE_END = "<!-- bench_scale:start -->", "<!-- bench_scale:end -->"
INPROC_START, INPROC_END = "<!-- bench_inprocess:start -->", "<!-- bench_inprocess:end -->"
IN_PROCESS_N = (300, 1000)
TERMS = "radial3,radial5,radial7,decentering2"
GRID, SIZE, SIGMA, PITCH = (12, 9), (1920, 1200), 0.3, 20.0
N_VIEWS, N_VIEWS_QUICK = (100, 300, 1000, 5000), (100,)
ROUNDS, ROUNDS_QUICK = 3, 1
ONE_CAMERA = (300, 1000, 5000)
RIGS = (2, 4, 16)
#: the largest rig's stations, for its own scaling rows (linear in the observations at a fixed rig)
RIG16_STATIONS = (125, 250, 1000)
RIG_STATIONS = 500
MRCAL_MAX_N = 1000      # mrcal-calibrate-cameras takes minutes beyond (its uncertainty step is dense)
RIG_SEEN = 0.4          # the fraction of the cameras that see each station


def _run(cmd: Sequence[str]) -> tuple[float, float, int, str]:
    """Wall seconds, peak resident memory (MB), exit code and the last line of stderr of one process."""
    with tempfile.TemporaryFile() as err:
        t = time.perf_counter()
        p = subprocess.Popen(list(cmd), stdout=subprocess.DEVNULL, stderr=err)
        _, status, usage = os.wait4(p.pid, 0)
        dt = time.perf_counter() - t
        p.returncode = os.waitstatus_to_exitcode(status)
        err.seek(0)
        lines = [ln for ln in err.read().decode("utf-8", "replace").splitlines() if ln.strip()]
    return dt, usage.ru_maxrss / 1024.0, p.returncode, lines[-1][:160] if lines else ""


def write_scene_files(folder: Path, n_views: int, seed: int) -> None:
    from rigcal.simulate import simulate_scene, write_scene
    ds, truth = simulate_scene(n_stations=n_views, terms=tuple(TERMS.split(",")), grid=GRID, image_size=SIZE,
                               pixel_sigma=SIGMA, pitch=PITCH, seed=seed)
    write_scene(folder, ds, truth)


def write_corners_vnl(folder: Path, out: Path) -> None:
    """The points of the .pts files as mrcal's corners file (``filename x y level``; a grid point outside
    the view as ``- -``), rows of the board in order."""
    from rigcal.io.pts import read_pts_folder
    ds = read_pts_folder(folder)
    lines = ["# filename x y level"]
    n = GRID[0] * GRID[1]
    for st in ds.stations:
        v = st.views[0]
        uv = {int(i): p for i, p in zip(v.point_ids, v.image_points)}
        for i in range(n):
            lines.append(f"{st.name}.png {float(uv[i][0])!r} {float(uv[i][1])!r} 0" if i in uv
                         else f"{st.name}.png - - -")
    out.write_text("\n".join(lines) + "\n")


def mrcal_command() -> str | None:
    return shutil.which("mrcal-calibrate-cameras")


def whole_process(n_views: Sequence[int], rounds: int, with_mrcal: bool = True) -> list[dict]:
    rows = []
    mrcal = mrcal_command() if with_mrcal else None
    for n in n_views:
        with tempfile.TemporaryDirectory() as d:
            d = Path(d)
            write_scene_files(d / "pts", n, seed=100 + n)
            tools = {
                "rigcal": [sys.executable, "-m", "rigcal.cli", "calibrate", str(d / "pts"), "--distortion", TERMS,
                           "--out", str(d / "result.json"), "--overwrite"],
                "opencv": [sys.executable, str(ROOT / "benchmarks" / "opencv_process.py"), str(d / "pts"),
                           str(d / "opencv.json")],
            }
            if mrcal is not None and n <= MRCAL_MAX_N:
                write_corners_vnl(d / "pts", d / "corners.vnl")
                tools["mrcal"] = [mrcal, "--corners-cache", str(d / "corners.vnl"), "--lensmodel",
                                  "LENSMODEL_OPENCV5", "--focal", "1400", "--object-spacing", str(PITCH),
                                  "--object-width-n", str(GRID[0]), "--object-height-n", str(GRID[1]),
                                  "--imagersize", str(SIZE[0]), str(SIZE[1]), "--outdir", str(d), "*.png"]
            runs: dict[str, list[tuple[float, float, int, str]]] = {k: [] for k in tools}
            for _ in range(rounds):
                for name, cmd in tools.items():
                    runs[name].append(_run(cmd))
            row = {"n": n, "points": None}
            for name, rs in runs.items():
                ok = [r for r in rs if r[2] == 0]
                row[name] = (statistics.median(r[0] for r in ok), max(r[1] for r in ok)) if ok else None
                if not ok:
                    row[f"{name}_failure"] = (statistics.median(r[0] for r in rs), rs[-1][3])
            row["points"] = int(sum(1 for line in open(d / "pts" / "shot0.pts") if line[:1] == " ") or 0)
            rows.append(row)
    return rows


def scale_child(kind: str, size: int) -> dict:
    """One configuration of the scale section, measured in this (child) process."""
    import resource

    import numpy as np

    from rigcal.calib.bundle import IntrinsicsOptions
    from rigcal.calib.init import initialise
    from rigcal.calib.stage1 import Stage1Options, build_problem, calibrate_stage1, state_from
    from rigcal.simulate import simulate_scene
    from rigcal.solve.lm import BlockLayout, _normal_equations, solve_damped
    terms = tuple(TERMS.split(","))
    if kind == "views":
        ds, _ = simulate_scene(n_stations=size, terms=terms, grid=GRID, image_size=SIZE, pixel_sigma=SIGMA, seed=7)
    else:
        cams, stations = (size, RIG_STATIONS) if kind == "cameras" else (16, size)
        ds, _ = simulate_scene(n_stations=stations, n_cameras=cams, terms=terms, grid=GRID, image_size=SIZE,
                               pixel_sigma=SIGMA, seed=7)
        ds = partial_visibility(ds, RIG_SEEN, seed=8)
    obs = ds.observations()
    seen = np.mean([[v.n_points > 0 for v in st.views] for st in ds.stations])
    init = initialise(ds, terms)
    ids = [s for s, T in enumerate(init.T_cam0_object) if T is not None]
    prob, _ = build_problem(obs, ds.n_stations, init.cameras, ids, IntrinsicsOptions())
    state = state_from(init.cameras, init.T_cam_cam0, [init.T_cam0_object[s] for s in ids])
    layout = BlockLayout.of(prob.block, prob.n_blocks)
    times = []
    for _ in range(3):
        t = time.perf_counter()
        ne, _, _ = _normal_equations(prob, state, layout, None)     # as the solver does: chunk by chunk
        dg, db = solve_damped(ne, 1e-3)
        prob.residuals(prob.retract(state, dg, db))
        times.append(time.perf_counter() - t)
    t = time.perf_counter()
    cal = calibrate_stage1(ds, Stage1Options(terms=terms))
    total = time.perf_counter() - t
    return {"kind": kind, "size": size, "points": int(len(obs.station)), "seen": float(seen),
            "iteration": statistics.median(times), "calibrate": total, "iterations": cal.solver.iterations,
            "termination": cal.solver.termination, "covariance": int(cal.covariance.matrix.shape[0]),
            "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


def partial_visibility(ds, fraction: float, seed: int):
    """The rig dataset with each station seen by a random ``fraction`` of the cameras (at least two, so
    that every station links cameras of the rig); the other views emptied."""
    from dataclasses import replace

    import numpy as np

    from rigcal.dataset import Dataset, Station
    rng = np.random.default_rng(seed)
    n_cam = ds.n_cameras
    k = max(2, int(round(fraction * n_cam)))
    stations = []
    for st in ds.stations:
        keep = set(rng.choice(n_cam, size=k, replace=False).tolist())
        views = [v if c in keep else replace(v, object_points=v.object_points[:0], image_points=v.image_points[:0],
                                             point_ids=v.point_ids[:0]) for c, v in enumerate(st.views)]
        stations.append(Station(views, st.T_world_tcp, st.name))
    return Dataset(stations, list(ds.camera_names))


def scale(configs: Sequence[tuple[str, int]]) -> list[dict]:
    out = []
    for kind, size in configs:
        r = subprocess.run([sys.executable, __file__, "--child-scale", kind, str(size)], capture_output=True,
                           text=True, timeout=3600)
        if r.returncode != 0:
            raise RuntimeError(f"scale child {kind} {size} failed: {r.stderr[-2000:]}")
        out.append(json.loads(r.stdout.strip().splitlines()[-1]))
    return out


def _f(x: float, digits: int = 3) -> str:
    return f"{x:.{digits}g}"


def process_section(rows: list[dict], rounds: int, quick: bool) -> str:
    mrcal = mrcal_command() if any("mrcal" in r or "mrcal_failure" in r for r in rows) else None
    head = (f"## Whole process: `rigcal calibrate` vs an OpenCV process{' vs mrcal' if mrcal else ''}\n\n"
            f"Generated {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC by `benchmarks/bench_stage1.py "
            f"--process`{' (--quick: not acceptance figures)' if quick else ''}; machine: {platform.platform()}, "
            f"{os.cpu_count()} CPUs. Scenes: {GRID[0]} x {GRID[1]} board, {SIZE[0]} x {SIZE[1]} px, radial "
            f"3rd/5th/7th order + decentering, sigma {SIGMA} px, as .pts files. rigcal: `rigcal calibrate DIR "
            f"--distortion {TERMS} --out result.json` (default options, rejection on); OpenCV: "
            "`benchmarks/opencv_process.py` (numpy reader, `cv2.calibrateCamera` k1 k2 p1 p2 k3, K and D as "
            "JSON)" + ("; mrcal: `mrcal-calibrate-cameras` on the same corners, LENSMODEL_OPENCV5"
                       if mrcal else "; mrcal-calibrate-cameras: not run in --quick" if quick and mrcal_command()
                       else "; mrcal-calibrate-cameras: not installed here (Debian package `mrcal`)")
            + f" (not run above N = {MRCAL_MAX_N}: minutes per run)"
            + f". Wall time from start to exit, median of {rounds} interleaved rounds; peak resident memory. "
            "Acceptance (issue 12 a): rigcal / OpenCV <= 0.5 at N = 300 and 1000; c) N = 5000 under 30 s and "
            "2 GB.\n")
    cols = ["views", "rigcal (s)", "rigcal peak (MB)", "OpenCV process (s)", "OpenCV peak (MB)",
            "rigcal / OpenCV"] + (["mrcal (s)", "rigcal / mrcal"] if mrcal else [])
    lines = ["| " + " | ".join(cols) + " |", "| " + " | ".join("---" for _ in cols) + " |"]
    for r in rows:
        rg, cv = r["rigcal"], r["opencv"]
        cells = [str(r["n"]), _f(rg[0]) if rg else "failed", _f(rg[1]) if rg else "-", _f(cv[0]) if cv else "failed",
                 _f(cv[1]) if cv else "-", _f(rg[0] / cv[0]) if rg and cv else "-"]
        if mrcal:
            mr = r.get("mrcal")
            fail = r.get("mrcal_failure")
            cells += [_f(mr[0]) if mr else f"failed after {_f(fail[0])} s" if fail else
                      ("not run" if r["n"] > MRCAL_MAX_N else "failed"),
                      _f(rg[0] / mr[0]) if rg and mr else "-"]
        lines.append("| " + " | ".join(cells) + " |")
    failures = sorted({r["mrcal_failure"][1] for r in rows if r.get("mrcal_failure")})
    note = ("\nmrcal's failures, as it printed them (its solve had finished; the exit is from the step after "
            "it): " + "; ".join(f"`{f}`" for f in failures) + "\n") if failures else ""
    return head + "\n" + "\n".join(lines) + "\n" + note


def scale_section(rows: list[dict], quick: bool) -> str:
    head = (f"## Scale: views and cameras\n\nGenerated {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC by "
            f"`benchmarks/bench_stage1.py --process`{' (--quick: not acceptance figures)' if quick else ''}. "
            "One child process per row: simulated scene (as above; rigs: C cameras x "
            f"{RIG_STATIONS} stations, each station seen by {RIG_SEEN:.0%} of the cameras (at least 2); `seen` = "
            "the fraction of (station, camera) views with points), the time "
            "of one LM iteration's work from the closed-form start (median of 3), then the whole default "
            "`calibrate_stage1` (rejection on) with the full covariance; peak resident memory of the process. "
            "Linear cost: per-iteration time / points constant (issue 12 c, d: within 25 %); the last rows "
            "grow the 16-camera rig's stations.\n")
    cols = ["configuration", "points", "seen", "one LM iteration (ms)", "per point (µs)", "calibrate (s)",
            "iterations", "covariance size", "peak (MB)"]
    lines = ["| " + " | ".join(cols) + " |", "| " + " | ".join("---" for _ in cols) + " |"]
    for r in rows:
        name = (f"1 camera, {r['size']} views" if r["kind"] == "views" else
                f"{r['size']} cameras x {RIG_STATIONS}" if r["kind"] == "cameras" else f"16 cameras x {r['size']}")
        lines.append("| " + " | ".join([name, str(r["points"]), _f(r["seen"], 2), _f(1e3 * r["iteration"]),
                                        _f(1e6 * r["iteration"] / r["points"]), _f(r["calibrate"]),
                                        str(r["iterations"]), f"{r['covariance']} + 6 per station",
                                        _f(r["rss_mb"])]) + " |")
    return head + "\n" + "\n".join(lines) + "\n"


def in_process(n_views: Sequence[int], rounds: int) -> list[dict]:
    """rigcal's default calibrate (rejection on) and without rejection against cv2.calibrateCamera, in
    this process, on the whole-process scenes (issue 12 b): median of interleaved rounds."""
    import cv2
    import numpy as np

    from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
    from rigcal.simulate import simulate_scene
    terms = tuple(TERMS.split(","))
    rows = []
    for n in n_views:
        ds, _ = simulate_scene(n_stations=n, terms=terms, grid=GRID, image_size=SIZE, pixel_sigma=SIGMA, pitch=PITCH,
                               seed=100 + n)
        obj = [v.object_points.astype(np.float32) for s in ds.stations for v in s.views[:1] if v.n_points >= 6]
        img = [v.image_points.astype(np.float32) for s in ds.stations for v in s.views[:1] if v.n_points >= 6]
        fns = {"reject": lambda: calibrate_stage1(ds, Stage1Options(terms=terms)),
               "plain": lambda: calibrate_stage1(ds, Stage1Options(terms=terms, reject=False)),
               "opencv": lambda: cv2.calibrateCamera(obj, img, ds.image_size(0), None, None)}
        times: dict[str, list[float]] = {k: [] for k in fns}
        for fn in fns.values():
            fn()                                   # warm-up
        for _ in range(rounds):
            for k, fn in fns.items():
                t = time.perf_counter()
                fn()
                times[k].append(time.perf_counter() - t)
        rows.append({"n": n, **{k: statistics.median(v) for k, v in times.items()}})
    return rows


def in_process_section(rows: list[dict], rounds: int, quick: bool) -> str:
    head = (f"## In process: `calibrate_stage1` vs cv2.calibrateCamera on the whole-process scenes\n\n"
            f"Generated {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC by `benchmarks/bench_stage1.py "
            f"--process`{' (--quick: not acceptance figures)' if quick else ''}. The scenes of the whole-process "
            f"section, in memory; rigcal with its default rejection and without (`reject=False`), terms {TERMS}; "
            "OpenCV `calibrateCamera` (k1 k2 p1 p2 k3, its own initialisation). Median of "
            f"{rounds} interleaved rounds after a warm-up. Acceptance (issue 12 b): default / OpenCV <= 0.5 at "
            "N = 1000.\n")
    cols = ["views", "rigcal default (s)", "rigcal, no rejection (s)", "cv2.calibrateCamera (s)",
            "default / OpenCV", "no rejection / OpenCV", "default / no rejection"]
    lines = ["| " + " | ".join(cols) + " |", "| " + " | ".join("---" for _ in cols) + " |"]
    for r in rows:
        lines.append("| " + " | ".join([str(r["n"]), _f(r["reject"]), _f(r["plain"]), _f(r["opencv"]),
                                        _f(r["reject"] / r["opencv"]), _f(r["plain"] / r["opencv"]),
                                        _f(r["reject"] / r["plain"])]) + " |")
    return head + "\n" + "\n".join(lines) + "\n"


def run_in_process_only(out: Path | None, quick: bool = False) -> str:
    rounds = ROUNDS_QUICK if quick else 5
    c = in_process_section(in_process(N_VIEWS_QUICK if quick else IN_PROCESS_N, rounds), rounds, quick)
    if out is not None:
        write_section(out, c, INPROC_START, INPROC_END)
    return c


def run_scale_only(out: Path | None) -> str:
    """Only the scale section (a few minutes; the whole-process section takes ten)."""
    b = scale_section(scale([("views", n) for n in ONE_CAMERA] + [("cameras", c) for c in RIGS]
                            + [("stations", n) for n in RIG16_STATIONS]), False)
    if out is not None:
        write_section(out, b, SCALE_START, SCALE_END)
    return b


def run(quick: bool, out: Path | None) -> str:
    rounds = ROUNDS_QUICK if quick else ROUNDS
    rows = whole_process(N_VIEWS_QUICK if quick else N_VIEWS, rounds, with_mrcal=not quick)   # mrcal: 8 s
    configs = ([("views", 300), ("cameras", 2)] if quick else
               [("views", n) for n in ONE_CAMERA] + [("cameras", c) for c in RIGS]
               + [("stations", n) for n in RIG16_STATIONS])
    scale_rows = scale(configs) if not quick else scale([("views", 300)])
    a, b = process_section(rows, rounds, quick), scale_section(scale_rows, quick)
    if out is not None:
        write_section(out, a, PROCESS_START, PROCESS_END)
        write_section(out, b, SCALE_START, SCALE_END)
    return a + "\n" + b + "\n" + run_in_process_only(out, quick)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 100 only, one round (smoke run)")
    ap.add_argument("--out", type=Path, default=None, help="Markdown file to update (default BENCHMARKS.md; "
                                                           "--quick only prints unless --out is given)")
    ap.add_argument("--scale-only", action="store_true", help="only the scale section")
    ap.add_argument("--in-process-only", action="store_true", help="only the in-process section")
    ap.add_argument("--child-scale", nargs=2, metavar=("KIND", "SIZE"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child_scale:
        print(json.dumps(scale_child(args.child_scale[0], int(args.child_scale[1]))))
        return 0
    out = args.out or (None if args.quick else ROOT / "BENCHMARKS.md")
    print(run_scale_only(out) if args.scale_only else run_in_process_only(out, args.quick) if args.in_process_only
          else run(args.quick, out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
