"""Lens models beyond the pinhole (issue 17): KB4 fisheye at the Cramer-Rao bound and beside
cv2.fisheye.calibrate, the splined model on KB4 data, the board warp, time per model.

Writes its tables into docs/lens-models.md (between the benchmark markers) and BENCHMARKS.md.

* KB4, 180-degree fisheye (simulated: 1280 x 1024, f = 323 px, KB4 truth, 25 stations of a 12 x 9
  board over the whole field up to 89 degrees off axis, 0.3 px noise), per seed: rigcal's KB4 (Stage 1,
  no rejection) and cv2.fisheye.calibrate (CALIB_RECOMPUTE_EXTRINSIC | CALIB_FIX_SKEW |
  CALIB_USE_INTRINSIC_GUESS with the equidistant guess f = min(w, h) / pi: its own start fails beyond
  about 75 degrees; the same points); per parameter RMS(error) / sqrt(CRB) over the seeds, the median |rigcal - cv2| / rigcal's
  std, and the time of each.
* Splined (12 x 11 knots over 200 degrees) fitted to the KB4 data: after the implied rotation,
  RMS and 99th percentile of |splined - truth| over the observed pixels, against the pixel noise.
* Board warp: 1 mm paraboloid over a 500 mm board (pinhole camera, 25 stations): recovery z and the
  fx bias when the warp is ignored, over seeds.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sections import doc_benchmark_main, write_section  # noqa: E402

from rigcal.analysis.crb import cramer_rao_covariance  # noqa: E402
from rigcal.analysis.diff import _fit_rotation  # noqa: E402
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1  # noqa: E402
from rigcal.camera import CameraModel  # noqa: E402
from rigcal.simulate.wide import fisheye_camera, simulate_wide_scene  # noqa: E402

START, END = "<!-- bench_lens: start -->", "<!-- bench_lens: end -->"
ROOT = Path(__file__).resolve().parent.parent


def cv2_fisheye(dataset):
    """cv2.fisheye.calibrate on the dataset's points: (params fx fy cx cy k1..k4, seconds)."""
    import cv2

    obj = [v.views[0].object_points.reshape(1, -1, 3).astype(np.float64) for v in dataset.stations]
    img = [v.views[0].image_points.reshape(1, -1, 2).astype(np.float64) for v in dataset.stations]
    w, h = dataset.stations[0].views[0].image_size
    # cv2's own initialisation fails on views beyond about 75 degrees ("minimumHomographyPoints"): it is
    # given the equidistant guess a user would type for a 180-degree lens, f = min(w, h) / pi, centred
    f0 = min(w, h) / np.pi
    K = np.array([[f0, 0, (w - 1) / 2], [0, f0, (h - 1) / 2], [0, 0, 1.0]])
    D = np.zeros((4, 1))
    t0 = time.perf_counter()
    flags = (cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
             | cv2.fisheye.CALIB_USE_INTRINSIC_GUESS)
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    rms, K, D, _, _ = cv2.fisheye.calibrate(obj, img, (w, h), K, D, flags=flags, criteria=crit)
    dt = time.perf_counter() - t0
    return np.r_[K[0, 0], K[1, 1], K[0, 2], K[1, 2], D.ravel()], dt


def kb4_study(seeds: int) -> tuple[list[str], dict]:
    truth = fisheye_camera()
    names = ["fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"]
    err, crb, std, vs_cv2, t_rig, t_cv2, fails = [], [], [], [], [], [], 0
    for seed in range(seeds):
        ds, tr = simulate_wide_scene(truth, n_stations=25, seed=1000 + seed, pixel_sigma=0.3)
        t0 = time.perf_counter()
        cal = calibrate_stage1(ds, Stage1Options(model="kb4", reject=False))
        t_rig.append(time.perf_counter() - t0)
        gnames, C = cramer_rao_covariance(ds, tr.cameras, tr.T_cam_cam0, tr.T_cam0_object, 0.3)
        idx = [gnames.index(f"cam0.{n}") for n in names]
        s = cal.camera_std(0)
        est = dict(zip(cal.cameras[0].param_names, cal.cameras[0].params))
        tru = dict(zip(truth.param_names, truth.params))
        err.append([est[n] - tru[n] for n in names])
        crb.append(np.sqrt(np.diag(C.global_cov)[idx]))
        std.append([s[n] for n in names])
        try:
            p_cv, dt = cv2_fisheye(ds)
            t_cv2.append(dt)
            vs_cv2.append((np.array([est[n] for n in names]) - p_cv) / np.array(std[-1]))
        except Exception:                                  # cv2 refuses ill-conditioned views at times
            fails += 1
    err, crb, std = np.array(err), np.array(crb), np.array(std)
    ratio = np.sqrt(np.mean(err ** 2, axis=0)) / np.sqrt(np.mean(crb ** 2, axis=0))
    z = np.sqrt(np.mean((err / std) ** 2, axis=0))
    vs = np.median(np.abs(np.array(vs_cv2)), axis=0) if vs_cv2 else np.full(len(names), np.nan)
    vs_max = np.max(np.abs(np.array(vs_cv2)), axis=0) if vs_cv2 else np.full(len(names), np.nan)
    rows = ["| parameter | RMS error / CRB | RMS error / reported std | median \\|rigcal - cv2\\| / std | max |",
            "| --- | --- | --- | --- | --- |"]
    rows += [f"| {n} | {r:.3f} | {zz:.3f} | {v:.3f} | {m:.2f} |" for n, r, zz, v, m in zip(names, ratio, z, vs, vs_max)]
    return rows, {"seeds": seeds, "max_ratio": float(ratio.max()), "t_rigcal": float(np.median(t_rig)),
                  "t_cv2": float(np.median(t_cv2)) if t_cv2 else float("nan"), "cv2_failures": fails,
                  "cv2_runs": len(vs_cv2)}


def spline_study(seeds: int) -> list[str]:
    truth = fisheye_camera()
    rows = ["| seed | stations | splined RMS residual [px] | RMS \\|splined - truth\\| [px] | 99 % [px] | "
            "KB4 fit: RMS \\|KB4 - truth\\| [px] | 99 % [px] | implied rotation [deg] | iterations | time [s] |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    q_all, e_all = [], []
    for seed in range(seeds):
        ds, _ = simulate_wide_scene(truth, n_stations=40, seed=2000 + seed, pixel_sigma=0.3)
        t0 = time.perf_counter()
        cal = calibrate_stage1(ds, Stage1Options(model="splined:12x11:200", reject=False))
        dt = time.perf_counter() - t0
        kb4 = calibrate_stage1(ds, Stage1Options(model="kb4", reject=False))
        q = ds.observations().image_points
        p = truth.unproject(q, normalize=True)
        errors, angle = [], 0.0
        for k, cam in enumerate((cal.cameras[0], kb4.cameras[0])):
            R, _ = _fit_rotation(cam, p, q)
            errors.append(np.linalg.norm(cam.project(p @ R.T) - q, axis=1))
            if k == 0:
                angle = np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
        e, e_kb4 = errors
        q_all.append(np.degrees(np.arccos(np.clip(p[:, 2], -1, 1))))
        e_all.append(e)
        rows.append(f"| {seed} | 40 | {cal.rms:.3f} | {np.sqrt(np.mean(e ** 2)):.3f} | {np.percentile(e, 99):.3f} | "
                    f"{np.sqrt(np.mean(e_kb4 ** 2)):.3f} | {np.percentile(e_kb4, 99):.3f} | {angle:.2f} | "
                    f"{cal.solver.iterations} | {dt:.1f} |")
    theta, e = np.concatenate(q_all), np.concatenate(e_all)
    rows += ["", "RMS \\|splined - truth\\| by the angle off axis, all seeds:", "",
             "| off axis [deg] | points | RMS [px] |", "| --- | --- | --- |"]
    for lo in range(0, 90, 15):
        m = (theta >= lo) & (theta < lo + 15)
        if m.any():
            rows.append(f"| {lo}-{lo + 15} | {int(m.sum())} | {np.sqrt(np.mean(e[m] ** 2)):.3f} |")
    return rows


def warp_study(seeds: int) -> list[str]:
    cam = CameraModel(1280, 960, 1100.0, 1101.0, 640.5, 479.0, 0.0, ("radial3", "radial5"), {"k1": -0.15, "k2": 0.05})
    warp = (1.0, 0.6)
    zs, bias_flat, bias_fit = [], [], []
    for seed in range(seeds):
        ds, _ = simulate_wide_scene(cam, n_stations=25, grid=(11, 8), pitch=50.0, pixel_sigma=0.2, seed=3000 + seed,
                                    max_angle_deg=28, warp=warp)
        flat = calibrate_stage1(ds, Stage1Options(reject=False))
        fit = calibrate_stage1(ds, Stage1Options(reject=False, board_warp="paraboloid"))
        w = fit.settings["board_warp"]
        zs.append((np.array(w["coefficients"]) - warp) / np.array(w["std"]))
        bias_flat.append((flat.cameras[0].fx - cam.fx) / flat.camera_std(0)["fx"])
        bias_fit.append((fit.cameras[0].fx - cam.fx) / fit.camera_std(0)["fx"])
    zs = np.array(zs)
    return ["| | mean | RMS | max \\|.\\| |", "| --- | --- | --- | --- |",
            f"| warp1 (error / std) | {zs[:, 0].mean():.2f} | {np.sqrt(np.mean(zs[:, 0] ** 2)):.2f} | "
            f"{np.abs(zs[:, 0]).max():.2f} |",
            f"| warp2 (error / std) | {zs[:, 1].mean():.2f} | {np.sqrt(np.mean(zs[:, 1] ** 2)):.2f} | "
            f"{np.abs(zs[:, 1]).max():.2f} |",
            f"| fx error / std, warp ignored | {np.mean(bias_flat):.1f} | {np.sqrt(np.mean(np.square(bias_flat))):.1f} | "
            f"{np.abs(bias_flat).max():.1f} |",
            f"| fx error / std, warp estimated | {np.mean(bias_fit):.2f} | {np.sqrt(np.mean(np.square(bias_fit))):.2f} | "
            f"{np.abs(bias_fit).max():.2f} |"]


def run(quick: bool, out: Path | None) -> str:
    n_kb4, n_spline, n_warp = (10, 1, 5) if quick else (120, 10, 40)
    t0 = time.perf_counter()
    kb4_rows, info = kb4_study(n_kb4)
    spline_rows = spline_study(n_spline)
    warp_rows = warp_study(n_warp)
    section = "\n".join([
        "## Lens models (benchmarks/bench_lens.py)", "",
        f"KB4 fisheye, 180 degrees, {info['seeds']} seeds (1280 x 1024, 25 stations of a 12 x 9 board up to 89 degrees "
        "off axis, 0.3 px): rigcal's KB4 against the Cramer-Rao bound at the truth, its reported std, and "
        f"cv2.fisheye.calibrate on the same points ({info['cv2_runs']} runs; cv2 failed on {info['cv2_failures']}).", "",
        *kb4_rows, "",
        f"Median time per calibration: rigcal {info['t_rigcal']:.2f} s, cv2.fisheye.calibrate {info['t_cv2']:.2f} s "
        f"(ratio {info['t_rigcal'] / info['t_cv2']:.2f}).", "",
        "Splined model (12 x 11 knots over 200 degrees) fitted to KB4 data (0.3 px noise), compared with the truth at "
        "the observed pixels after the implied rotation (fitted as rigcal diff does: the spline's camera frame is fixed "
        "by its rotation constraint, not by the truth's). The noise is 0.3 px per axis, 0.42 px in norm; the "
        "residual RMS is in norm:", "",
        *spline_rows, "",
        f"Board warp: 1 mm (c1) and 0.6 mm (c2) paraboloid over a 500 x 350 mm board, {n_warp} seeds, 0.2 px:", "",
        *warp_rows, "",
        f"(run time {time.perf_counter() - t0:.0f} s)"])
    if out is not None:
        write_section(out, section, START, END)
        write_section(ROOT / "BENCHMARKS.md", section, START, END)
    return section


def main(argv=None) -> int:
    return doc_benchmark_main(run, __doc__.splitlines()[0], "lens-models.md", argv)


if __name__ == "__main__":
    raise SystemExit(main())
