"""The model check and the automatic choice of terms (issue 25): real data, selection, false alarms,
compare-models, cost, and the start for strong lenses.

Writes its tables into docs/model-check.md (between the benchmark markers) and BENCHMARKS.md.

* Real data (../shared/data when present): the ROS-Industrial 10 x 10 dot grid with the default (auto)
  against radial3,radial5,radial7,decentering2, and the warning of radial3,radial5; the bundled OpenCV
  stereo set; each set's chosen terms and verdict.
* Selection: simulated lenses with known terms (radial only, radial + decentering, radial + decentering +
  thinprism4, strong radial7; 1280 x 960, 20 stations, 0.3 px), per seed the terms auto chooses, which
  terms the truth has whose omission biases fx, fy, cx or cy by more than 2 sigma (a fit without the term
  on the same data), and the terms added that the truth lacks.
* False alarms: data simulated with exactly the fitted model; the share of seeds whose check warns.
* compare-models on simulated callab, rational, KB4 (180 degrees) and omni scenes.
* Cost at N = 100 views: Stage 1 with fixed terms, the model check, auto (medians over repeats).
* The strong-lens start: 1920 x 1080 lenses, k1 -0.45 .. 0.2 at a normalised corner radius of 1.0, 40 views
  of small boards (15-70 % of the image width) anywhere in the image, tilted 10-40 degrees: does Stage 1 end
  at the optimum it reaches from the truth, and how often is the truth beyond 3 sigma.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sections import doc_benchmark_main, write_section  # noqa: E402

from rigcal.analysis.compare_models import compare_models  # noqa: E402
from rigcal.analysis.model_check import check_model  # noqa: E402
from rigcal.calib.init import InitialGuess  # noqa: E402
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1  # noqa: E402
from rigcal.camera import CameraModel  # noqa: E402
from rigcal.dataset import Dataset, Station, View  # noqa: E402
from rigcal.errors import RigcalError  # noqa: E402
from rigcal.geometry import matrix_from_rotvec  # noqa: E402
from rigcal.simulate import simulate_scene  # noqa: E402
from rigcal.simulate.scene import visible_mask  # noqa: E402
from rigcal.simulate.wide import fisheye_camera, simulate_wide_scene  # noqa: E402

START, END = "<!-- bench_model_check: start -->", "<!-- bench_model_check: end -->"
ROOT = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("RIGCAL_SHARED_DATA", ROOT.parent / "shared" / "data"))
PINHOLE = ("fx", "fy", "cx", "cy")

LENSES = {
    "radial only": ({"k1": -0.25, "k2": 0.08}, ("radial3", "radial5")),
    "radial + decentering": ({"k1": -0.25, "k2": 0.08, "p1": 0.0015, "p2": -0.001},
                             ("radial3", "radial5", "decentering2")),
    "with thin prism (4th order)": ({"k1": -0.25, "k2": 0.08, "p1": 0.0015, "p2": -0.001, "s2": 0.004, "s4": -0.003},
                                    ("radial3", "radial5", "decentering2", "thinprism4")),
    "strong radial7": ({"k1": -0.35, "k2": 0.15, "k3": -0.06}, ("radial3", "radial5", "radial7")),
}


def lens_scene(distortion, terms, seed, n_stations=20, sigma=0.3):
    rng = np.random.default_rng(seed)
    cam = CameraModel(1280, 960, 1000 + rng.normal(0, 20), 1000.5, 640 + rng.normal(0, 10), 480 + rng.normal(0, 10),
                      terms=terms, distortion=distortion)
    ds, _ = simulate_scene(n_stations=n_stations, cameras=[cam], pixel_sigma=sigma, seed=seed)
    return ds, cam


def _z(cal, cam) -> float:
    """The largest |estimate - truth| / std of fx, fy, cx, cy."""
    c, sd = cal.cameras[0], cal.camera_std(0)
    return max(abs(getattr(c, k) - getattr(cam, k)) / sd[k] for k in PINHOLE)


# ------------------------------------------------------------------------------------------ real data

def _ic_detections():
    from rigcal.pipeline.detection import detect_images
    folder = SHARED / "ic_handeye_circlegrid_10x10" / "images"
    if not folder.exists():
        return None
    return detect_images([folder], "circles:10x10:25.4", progress=False, workers=1).dataset


def real_section(lines: list[str]) -> None:
    ds = _ic_detections()
    if ds is None:
        lines.append(f"(real data skipped: {SHARED} absent)\n")
        return
    auto = calibrate_stage1(ds, Stage1Options(terms="auto"))
    ref = calibrate_stage1(ds, Stage1Options(terms=("radial3", "radial5", "radial7", "decentering2")))
    r35 = calibrate_stage1(ds, Stage1Options(terms=("radial3", "radial5")))
    lines += ["### Real data: the ROS-Industrial 10 x 10 dot grid (15 views, rigcal's detections)", "",
              "| fit | terms | cx (px) | cy (px) | model check |", "| --- | --- | --- | --- | --- |"]
    for label, cal in (("default (auto)", auto), ("radial3,radial5,radial7,decentering2", ref),
                       ("radial3,radial5", r35)):
        c, sd = cal.cameras[0], cal.camera_std(0)
        mc = check_model(cal)
        lines.append(f"| {label} | {','.join(c.terms)} | {c.cx:.2f} ± {sd['cx']:.2f} | {c.cy:.2f} ± {sd['cy']:.2f} | "
                     f"{'adequate' if mc.adequate else 'not adequate'} |")
    a, b = auto.cameras[0], ref.cameras[0]
    sa, sb = auto.camera_std(0), ref.camera_std(0)
    z = max(abs(getattr(a, k) - getattr(b, k)) / np.hypot(sa[k], sb[k]) for k in ("cx", "cy"))
    lines += ["", f"auto against the radial7 + decentering2 fit: {z:.2f} combined sigma (cx, cy).  "
              "radial3,radial5 warns:", "", "```", check_model(r35).warnings()[0], "```", ""]


# ------------------------------------------------------------------------------------------ selection

def selection_section(lines: list[str], n: int) -> None:
    lines += ["### Selection: the terms auto chooses on lenses with known terms", "",
              f"{n} seeds per lens (1280 x 960, 20 stations, 0.3 px).  *needed*: a term of the truth whose omission "
              "(a fit with the truth's other terms, same data) biases fx, fy, cx or cy by more than 2 sigma; "
              "*picked*: auto chose it in those seeds; *extra*: seeds where auto added a term the truth lacks.", "",
              "| lens | truth's terms | needed in (seeds) | picked when needed | extra terms | median time auto / fixed |",
              "| --- | --- | --- | --- | --- | --- |"]
    for name, (dist, terms) in LENSES.items():
        needed = {t: 0 for t in terms}
        picked = {t: 0 for t in terms}
        extra = 0
        ratio = []
        for seed in range(n):
            ds, cam = lens_scene(dist, terms, seed)
            t0 = time.perf_counter()
            auto = calibrate_stage1(ds, Stage1Options(terms="auto"))
            t1 = time.perf_counter()
            calibrate_stage1(ds, Stage1Options(terms=terms))
            t2 = time.perf_counter()
            ratio.append((t1 - t0) / (t2 - t1))
            chosen = set(auto.cameras[0].terms)
            extra += bool(chosen - set(terms))
            for t in terms:
                rest = tuple(x for x in terms if x != t and not (t == "decentering2" and x == "decentering4"))
                try:
                    z = _z(calibrate_stage1(ds, Stage1Options(terms=rest)), cam)
                except RigcalError:
                    z = np.inf
                if z > 2.0:
                    needed[t] += 1
                    picked[t] += t in chosen
        cells = ", ".join(f"{t} {needed[t]}" for t in terms)
        got = ", ".join(f"{t} {picked[t]}/{needed[t]}" for t in terms if needed[t])
        lines.append(f"| {name} | {','.join(terms)} | {cells} | {got or '-'} | {extra}/{n} | {np.median(ratio):.2f} |")
    lines.append("")


def false_alarm_section(lines: list[str], n: int) -> None:
    lines += ["### No false alarm: data simulated with exactly the fitted model", "",
              "| model | seeds | warned | by: missing term / residual structure / cross-validation |",
              "| --- | --- | --- | --- |"]
    for name in ("radial only", "radial + decentering"):
        dist, terms = LENSES[name]
        warned, why = 0, [0, 0, 0]
        for seed in range(n):
            ds, _ = lens_scene(dist, terms, 10_000 + seed)
            mc = check_model(calibrate_stage1(ds, Stage1Options(terms=terms))).cameras[0]
            if mc.adequate:
                continue
            warned += 1
            lim = mc.level / mc.n_tests
            why[0] += bool(mc.missing)
            why[1] += (mc.residual_structure.get("p") or 1.0) < lim
            why[2] += (mc.cross_validation.get("p") or 1.0) < lim
        lines.append(f"| {','.join(terms)} | {n} | {warned} ({100 * warned / n:.1f} %) | {why[0]} / {why[1]} / {why[2]} |")
    lines.append("")


# ------------------------------------------------------------------------------------------ compare-models

def compare_scene(kind: str, seed: int):
    if kind == "callab":
        return lens_scene(*LENSES["radial + decentering"], seed)[0]
    if kind == "rational":
        cam = CameraModel(1280, 960, 500, 500.3, 641, 478, model="rational",
                          terms=("radial3", "radial5", "radial7", "rational2", "rational4", "rational6", "decentering2",
                                 "thinprism2"),
                          distortion={"k1": 0.8, "k2": 0.2, "k4": 1.2, "k5": 0.5, "p1": 0.002, "p2": -0.0015,
                                      "s1": 0.004, "s3": -0.003})
        return simulate_scene(n_stations=20, cameras=[cam], seed=seed)[0]
    if kind == "kb4":
        return simulate_wide_scene(fisheye_camera(fov_deg=180), n_stations=20, seed=seed)[0]
    cam = CameraModel(1280, 1024, 900, 900.6, 641, 510, model="omni",
                      distortion={"xi": 1.8, "k1": -0.1, "k2": 0.02, "p1": 0.02, "p2": -0.015})
    return simulate_wide_scene(cam, n_stations=20, seed=seed, max_angle_deg=95)[0]


def compare_section(lines: list[str], n: int) -> None:
    lines += ["### compare-models: the true family recommended", "",
              "| scene | seeds | recommended (count) |", "| --- | --- | --- |"]
    for kind in ("callab", "rational", "kb4", "omni"):
        got: dict[str, int] = {}
        for seed in range(n):
            r = compare_models(compare_scene(kind, seed), ["callab", "rational", "kb4", "omni"], Stage1Options())
            got[str(r.recommended)] = got.get(str(r.recommended), 0) + 1
        lines.append(f"| {kind} | {n} | {', '.join(f'{k} {v}' for k, v in sorted(got.items(), key=lambda x: -x[1]))} |")
    lines.append("")


# ------------------------------------------------------------------------------------------ cost

def cost_section(lines: list[str], repeats: int) -> None:
    ds, _ = lens_scene(*LENSES["radial + decentering"], 7, n_stations=100)
    fixed, check, auto = [], [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        cal = calibrate_stage1(ds, Stage1Options(terms=("radial3", "radial5", "decentering2")))
        t1 = time.perf_counter()
        check_model(cal)
        t2 = time.perf_counter()
        calibrate_stage1(ds, Stage1Options(terms="auto"))
        t3 = time.perf_counter()
        fixed.append(t1 - t0)
        check.append(t2 - t1)
        auto.append(t3 - t2)
    f, c, a = (float(np.median(x)) for x in (fixed, check, auto))
    lines += ["### Cost at N = 100 views (radial + decentering lens; medians of "
              f"{repeats} repeats, this machine)", "",
              "| Stage 1, fixed terms | model check | check / Stage 1 | auto (from radial3,radial5) | auto / fixed |",
              "| --- | --- | --- | --- | --- |",
              f"| {f:.3f} s | {c:.3f} s | {c / f:.2f} | {a:.3f} s | {a / f:.2f} |", ""]


# ------------------------------------------------------------------------------------------ strong lenses

def strong_lens_scene(cam, seed, n_views=40, grid=(11, 8), pitch=30.0, sigma=0.2):
    """Small whole boards anywhere in the image, tilted 10-40 degrees; the dataset and the true poses."""
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.arange(grid[0]), np.arange(grid[1]))
    X = np.stack([gx.ravel() * pitch, gy.ravel() * pitch, np.zeros(gx.size)], 1)
    X -= X.mean(0)
    lo = rng.uniform(0.15, 0.5)
    views, poses = [], []
    while len(views) < n_views:
        Z = cam.fx * pitch * (grid[0] - 1) / (rng.uniform(lo, lo + 0.2) * cam.width)
        ray = cam.unproject(np.array([[rng.uniform(0.1, 0.9) * cam.width, rng.uniform(0.1, 0.9) * cam.height]]))[0]
        if not np.all(np.isfinite(ray)):
            continue
        t, phi = np.deg2rad(rng.uniform(10, 40)), rng.uniform(0, 2 * np.pi)
        R = matrix_from_rotvec(t * np.array([np.cos(phi), np.sin(phi), 0])) @ matrix_from_rotvec([0, 0, rng.uniform(-.5, .5)])
        C = ray / ray[2] * Z
        m, uv = visible_mask(cam, X @ R.T + C)
        if m.sum() < len(X):
            continue
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, C
        poses.append(T)
        views.append(Station([View(X.copy(), uv + rng.normal(0, sigma, uv.shape), cam.image_size,
                                   np.arange(len(X)))], None, f"v{len(views)}"))
    return Dataset(views, [cam.name]), poses


def strong_lens_section(lines: list[str], n: int) -> None:
    W, H = 1920, 1080
    lines += ["### The start for strong lenses", "",
              f"{n} seeds per lens: 1920 x 1080, fx = the half-diagonal (normalised corner radius 1.0), 40 views of "
              "an 11 x 8 board spanning 15-70 % of the image width anywhere in the image, tilted 10-40 degrees, "
              "0.2 px.  *at the optimum*: Stage 1 ends where it ends from the true values (fx, fy, cx, cy within "
              "0.05 sigma, the same cost); *beyond 3 sigma*: the largest |error| / std of fx, fy, cx, cy exceeds 3 "
              "(about 1 % by the noise alone).", "",
              "| model | k1 | at the optimum | beyond 3 sigma | failed |", "| --- | --- | --- | --- | --- |"]
    for model in ("callab", "rational"):
        terms = ("radial3", "radial5") if model == "callab" else ("radial3", "radial5", "rational2")
        for k1 in (-0.45, -0.3, -0.15, 0.1, 0.2):
            k2 = 0.1 * k1 * k1 if k1 < 0 else -0.1 * k1
            dist = {"k1": k1, "k2": k2} if model == "callab" else {"k1": k1 + 0.2, "k2": k2, "k4": 0.2}
            same = beyond = failed = 0
            for seed in range(n):
                rng = np.random.default_rng(seed + 1000)
                f = 0.5 * np.hypot(W, H)
                cam = CameraModel(W, H, f, f * 1.001, W / 2 - 0.5 + rng.normal(0, 15), H / 2 - 0.5 + rng.normal(0, 15),
                                  terms=terms, distortion=dist, model=model)
                ds, T = strong_lens_scene(cam, seed)
                opts = Stage1Options(model=model, terms=terms, reject=False)
                try:
                    cal = calibrate_stage1(ds, opts)
                except RigcalError:
                    failed += 1
                    continue
                ref = calibrate_stage1(ds, opts, initial=InitialGuess([cam], [np.eye(4)], T, [T]))
                sd = ref.camera_std(0)
                d = max(abs(getattr(cal.cameras[0], k) - getattr(ref.cameras[0], k)) / sd[k] for k in PINHOLE)
                same += d < 0.05 and abs(cal.solver.final_cost - ref.solver.final_cost) <= 1e-6 * ref.solver.final_cost
                beyond += _z(cal, cam) > 3.0
            lines.append(f"| {model} | {k1:+.2f} | {same}/{n} | {beyond}/{n} | {failed}/{n} |")
    lines.append("")


def run(quick: bool, out: Path | None) -> str:
    n_sel, n_fa, n_cmp, n_init, reps = (5, 20, 2, 3, 2) if quick else (50, 200, 10, 50, 5)
    lines = ["## Model check and automatic terms (benchmarks/bench_model_check.py)", ""]
    t0 = time.time()
    real_section(lines)
    selection_section(lines, n_sel)
    false_alarm_section(lines, n_fa)
    compare_section(lines, n_cmp)
    cost_section(lines, reps)
    strong_lens_section(lines, n_init)
    lines.append(f"({time.time() - t0:.0f} s on this machine.)")
    text = "\n".join(lines)
    if out is not None:
        write_section(out, text, START, END)
        write_section(ROOT / "BENCHMARKS.md", text, START, END)
    return text


if __name__ == "__main__":
    sys.exit(doc_benchmark_main(run, __doc__.splitlines()[0], "model-check.md"))
