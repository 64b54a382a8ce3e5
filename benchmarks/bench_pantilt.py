"""Issue 15's figures for docs/pantilt.md: the pan-tilt calibration's accuracy against its reported
uncertainty, triangulation with the calibrated head, and two calibrations from different points.

* a) 200 simulated calibrations of the Biclops-like head (``rigcal pantilt simulate``'s), 60
  configurations, 0.5 px: per parameter the RMS of (estimate - truth) / std, the largest |z|, the point's
  error.
* b) 20 calibrations x 100 new points 1 m from the head, 1 px noise: per axis the RMS of error / std
  (std from the pixel noise and the calibration's covariance), the RMS error with the calibration and
  with the true parameters, and the depth error's geometry.
* c) one head calibrated from two different unknown points (seed 004's Table I): the parameters side
  by side and their difference over the combined std.

Run: ``python benchmarks/bench_pantilt.py [--quick] [--out docs/pantilt.md]`` (about two minutes).
"""

from __future__ import annotations

import datetime as _dt
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sections import doc_benchmark_main, write_section  # noqa: E402

START, END = "<!-- bench_pantilt:start -->", "<!-- bench_pantilt:end -->"


def run(quick: bool, out: Path | None) -> str:
    from rigcal.pantilt.plan import biclops_design
    from rigcal.pantilt.studies import parameter_study, triangulation_study, two_point_comparison

    design = biclops_design()
    t0 = time.perf_counter()
    ps = parameter_study(10 if quick else 200, design)
    t_a = time.perf_counter() - t0
    rms = np.sqrt(np.mean(ps.z ** 2, axis=0))
    worst = np.max(np.abs(ps.z), axis=0)
    lines = ["## Pan-tilt calibration: simulated figures", "",
             f"Generated {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC by `benchmarks/bench_pantilt.py`"
             f"{' --quick (not acceptance figures)' if quick else ''}.", "",
             f"### a) {ps.z.shape[0]} calibrations, 60 configurations, 0.5 px noise ({t_a:.0f} s)", "",
             f"Pooled RMS of (estimate - truth) / std over every parameter and run: **{np.sqrt(np.mean(ps.z ** 2)):.3f}**; "
             f"|z| > 3 in {100 * np.mean(np.abs(ps.z) > 3):.2f} % of {ps.z.size} values. The point's error: median "
             f"{np.median(ps.point_error_mm):.2f} mm, largest {np.max(ps.point_error_mm):.2f} mm (the point 1.2 m from "
             "the head's nominal position).", "",
             "| parameter | RMS of error / std | largest abs(error / std) |", "| --- | --- | --- |"]
    lines += [f"| {n} | {r:.2f} | {w:.2f} |" for n, r, w in zip(ps.names, rms, worst)]
    t0 = time.perf_counter()
    ts = triangulation_study(4 if quick else 20, 100)
    t_b = time.perf_counter() - t0
    zr = np.sqrt(np.mean(ts.z ** 2, axis=0))
    er = np.sqrt(np.mean(ts.error ** 2, axis=0))
    et = np.sqrt(np.mean(ts.error_truth ** 2, axis=0))
    sr = np.sqrt(np.mean(ts.std ** 2, axis=0))
    sp = np.sqrt(np.mean(ts.std_pixels ** 2, axis=0))
    share = np.sqrt(np.maximum(sr ** 2 - sp ** 2, 0.0))
    lines += ["", f"### b) triangulation of {len(ts.z)} new points 1 m from the head, 1 px noise ({t_b:.0f} s)", "",
              "| axis (robot base) | RMS error / std | RMS error | RMS error, true parameters | reported std RMS | "
              "of it, pixel noise | of it, the calibration | RMS error / sqrt(truth^2 + calibration^2) |",
              "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for k, axis in enumerate("XYZ"):
        lines.append(f"| {axis} | {zr[k]:.3f} | {er[k]:.3g} mm | {et[k]:.3g} mm | {sr[k]:.3g} mm | {sp[k]:.3g} mm | "
                     f"{share[k]:.3g} mm | {er[k] / np.hypot(et[k], share[k]):.3f} |")
    t0 = time.perf_counter()
    tp = two_point_comparison(0, design)
    t_c = time.perf_counter() - t0
    lines += ["", f"### c) one head, two unknown points ({t_c:.0f} s)", "",
              f"Point A at ({', '.join(f'{v:.0f}' for v in tp.true_points[0])}) mm, found at "
              f"({', '.join(f'{v:.2f}' for v in tp.points[0])}) +- ({', '.join(f'{v:.2f}' for v in tp.point_std[0])}); "
              f"point B at ({', '.join(f'{v:.0f}' for v in tp.true_points[1])}) mm, found at "
              f"({', '.join(f'{v:.2f}' for v in tp.points[1])}) +- ({', '.join(f'{v:.2f}' for v in tp.point_std[1])}). "
              f"Largest abs(difference / combined std) {np.max(np.abs(tp.z)):.2f}; RMS {np.sqrt(np.mean(tp.z ** 2)):.2f}.",
              "", "| parameter | from point A | from point B | difference / combined std |", "| --- | --- | --- | --- |"]
    lines += [f"| {n} | {a:.4f} +- {sa:.2g} | {b:.4f} +- {sb:.2g} | {z:+.2f} |"
              for n, a, b, sa, sb, z in zip(tp.names, tp.a, tp.b, tp.std_a, tp.std_b, tp.z)]
    section = "\n".join(lines) + "\n"
    if out is not None:
        write_section(out, section, START, END)
    return section


def main(argv=None) -> int:
    return doc_benchmark_main(run, __doc__.splitlines()[0], "pantilt.md", argv)


if __name__ == "__main__":
    raise SystemExit(main())
