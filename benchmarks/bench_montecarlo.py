"""Issue 16's figures for docs/montecarlo.md: seed 001's tables from rigcal's Monte Carlo, first order
beside, and the engine's speed on this machine.

* The seed's set-up (``rigcal simulate OUT --projector``'s scenario.toml): DLC-DLC, Tsai-DLC and
  Zhang-DLC, 5000 trials each: the camera's and the projector's T, R errors, the measurement errors,
  Anderson-Darling p, and the first-order std.
* Small perturbations (0.5 % sensor data, 0.05 px): Monte Carlo std over first-order std per quantity.
* Speed: 5000 Zhang-DLC trials with 1 worker (this process) and 2 (a local cluster), identical results;
  and, as the machine's own ceiling, two independent 1-worker runs at once against one alone.

Run: ``python benchmarks/bench_montecarlo.py [--quick] [--out docs/montecarlo.md]`` (about ten minutes).
"""

from __future__ import annotations

import datetime as _dt
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sections import doc_benchmark_main, write_section  # noqa: E402

START, END = "<!-- bench_montecarlo:start -->", "<!-- bench_montecarlo:end -->"
ROWS = (("Tx", "Ty", "Tz", "Rx", "Ry", "Rz"), ("Tx_p", "Ty_p", "Tz_p", "Rx_p", "Ry_p", "Rz_p"),
        ("Xc", "Yc"), ("Xp", "Yp", "Xcp", "Ycp"))
TITLES = ("Table 1: the camera's translation (mm) and rotation (degrees) errors",
          "Table 3: the projector's translation and rotation errors",
          "Table 2: the camera's measurement errors (mm)",
          "Table 4: the projector's and the camera-projector pair's measurement errors (mm)")


def _tables(doc: dict) -> list[str]:
    pipes = list(doc["pipelines"])
    lines = []
    for title, rows in zip(TITLES, ROWS):
        lines += ["", f"#### {title}", "",
                  "| | " + " | ".join(f"{p} mean | {p} std | {p} first-order std | {p} AD p" for p in pipes) + " |",
                  "| --- |" + " --- | --- | --- | --- |" * len(pipes)]
        for q in rows:
            cells = []
            for p in pipes:
                v = doc["pipelines"][p]["quantities"][q]
                cells += [f"{v['mean']:.4g}", f"{v['std']:.4g}", f"{v['first_order_std']:.4g}", f"{v['ad_p']:.2f}"]
            lines.append(f"| {q} | " + " | ".join(cells) + " |")
    return lines


def _cli_time(args: list[str]) -> float:
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "rigcal.cli"] + args, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(r.stderr[-2000:])
    return time.perf_counter() - t


def run(quick: bool, out: Path | None) -> str:
    import tomllib

    from rigcal.montecarlo.engine import run_montecarlo
    from rigcal.montecarlo.pipelines import QUANTITIES
    from rigcal.montecarlo.scenario import parse_scenario, seed_scenario_text

    trials = 300 if quick else 5000
    seed_doc = tomllib.loads(seed_scenario_text())
    t0 = time.perf_counter()
    res = run_montecarlo(parse_scenario(seed_doc), trials=trials, progress=False)
    t_seed = time.perf_counter() - t0
    doc = res.to_json()
    lines = ["## Monte Carlo: seed 001's tables, by rigcal", "",
             f"Generated {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC by `benchmarks/bench_montecarlo.py`"
             f"{' --quick (not acceptance figures)' if quick else ''}.", "",
             f"### The seed's set-up: {trials} trials per pipeline ({t_seed:.0f} s, {res.batch.mode}, "
             f"{res.batch.workers} worker(s))",
             "", "Pixel noise 0.2 px; +-5 % (2 sigma) on dx, dy, Cu, Cv, taken by Tsai; the camera's k1 = 0.0015. "
             "Means and std over the trials, the first-order std of the same scenario, the Anderson-Darling p "
             "of normality."]
    lines += _tables(doc)
    rms = {p: {q: float(np.hypot(doc["pipelines"][p]["quantities"][q]["mean"], doc["pipelines"][p]["quantities"][q]["std"]))
               for q in ("Xc", "Yc", "Xp", "Yp", "Xcp", "Ycp")} for p in doc["pipelines"]}
    lines += ["", "RMS of the measurement errors (sqrt(mean^2 + std^2), mm):", "",
              "| | " + " | ".join(rms) + " |", "| --- |" + " --- |" * len(rms)]
    for q in ("Xc", "Yc", "Xp", "Yp", "Xcp", "Ycp"):
        lines.append(f"| {q} | " + " | ".join(f"{rms[p][q]:.4g}" for p in rms) + " |")
    # small perturbations: Monte Carlo against first order
    small = parse_scenario({"pipelines": ["dlc-dlc", "tsai-dlc", "zhang-dlc"], "pixel_sigma": 0.05,
                            "perturb": {"dx": 0.005, "dy": 0.005, "Cu": 0.005, "Cv": 0.005}})
    t0 = time.perf_counter()
    sm = run_montecarlo(small, trials=300 if quick else 2000, progress=False)
    t_small = time.perf_counter() - t0
    lines += ["", f"### Small perturbations: Monte Carlo std / first-order std ({sm.trials} trials, {t_small:.0f} s)", "",
              "0.05 px, +-0.5 % on the sensor data. The sampling error of a std over n trials is about "
              f"1/sqrt(2n) = {100 / np.sqrt(2 * sm.trials):.1f} %.", "",
              "| quantity | " + " | ".join(small.pipelines) + " |", "| --- |" + " --- |" * len(small.pipelines)]
    worst = 0.0
    for k, q in enumerate(QUANTITIES):
        ratios = [float(np.nanstd(sm.samples[p][:, k], ddof=1) / sm.first_order[p][k]) for p in small.pipelines]
        worst = max(worst, max(abs(r - 1) for r in ratios))
        lines.append(f"| {q} | " + " | ".join(f"{r:.3f}" for r in ratios) + " |")
    lines += ["", f"Largest departure from 1: {100 * worst:.1f} %."]
    # speed
    with tempfile.TemporaryDirectory() as d:
        scen = Path(d) / "zhang.toml"
        n = 500 if quick else 5000
        scen.write_text(f'trials = {n}\nseed = 7\npipelines = ["zhang-dlc"]\npixel_sigma = 0.2\n')
        base = ["montecarlo", str(scen), "--no-first-order", "--overwrite"]
        # interleaved rounds (the machine is shared and noisy): the medians and each round's ratio
        rounds = 1 if quick else 3
        t1s, t2s = [], []
        for _ in range(rounds):
            t2s.append(_cli_time(base + ["--workers", "2", "--out", str(Path(d) / "w2.json")]))
            t1s.append(_cli_time(base + ["--workers", "1", "--out", str(Path(d) / "w1.json")]))
        t1, t2 = float(np.median(t1s)), float(np.median(t2s))
        import json
        a, b = (json.loads((Path(d) / f).read_text())["pipelines"]["zhang-dlc"]["quantities"] for f in ("w1.json",
                                                                                                     "w2.json"))
        same = all(a[q]["mean"] == b[q]["mean"] and a[q]["std"] == b[q]["std"] for q in a)
        # the machine's ceiling: two independent one-worker runs at once
        m = 400 if quick else 1500
        scen.write_text(f'trials = {m}\nseed = 7\npipelines = ["zhang-dlc"]\npixel_sigma = 0.2\n')
        one = _cli_time(base + ["--workers", "1", "--out", str(Path(d) / "x.json")])
        t = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-m", "rigcal.cli"] + base + ["--workers", "1", "--out",
                                  str(Path(d) / f"p{k}.json")], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                 for k in range(2)]
        for p in procs:
            p.wait()
        both = time.perf_counter() - t
    lines += ["", f"### Speed ({n} Zhang-DLC trials, whole command, no first order)", "",
              f"Median of {rounds} interleaved round(s); per round (1 worker / 2 workers): "
              + ", ".join(f"{a:.1f} / {b:.1f} s ({a / b:.2f}x)" for a, b in zip(t1s, t2s)) + ".", "",
              "| workers | seconds | speed-up |", "| --- | --- | --- |",
              f"| 1 (this process) | {t1:.1f} | 1.00 |",
              f"| 2 (this process and a local cluster of 1 worker process) | {t2:.1f} | {t1 / t2:.2f} |", "",
              f"Identical results with 1 and 2 workers: {'yes' if same else 'NO'}. The machine's ceiling for two "
              f"processes: two independent 1-worker runs of {m} trials at once take {both:.1f} s against "
              f"{one:.1f} s for one alone, a throughput of {2 * one / both:.2f}x."]
    section = "\n".join(lines) + "\n"
    if out is not None:
        write_section(out, section, START, END)
    return section


def main(argv=None) -> int:
    return doc_benchmark_main(run, __doc__.splitlines()[0], "montecarlo.md", argv)


if __name__ == "__main__":
    raise SystemExit(main())
