"""The Monte Carlo report: per pipeline the seed's tables (mean, std, first-order std, Anderson-Darling),
the histograms of the measurement errors with their normal fit, and the convergence plot (each
quantity's std against the number of trials, as seed 001 chose its 5000).  One self-contained HTML
file, like ``rigcal report``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rigcal.io.textfile import write_texts_atomic
from rigcal.montecarlo.engine import MonteCarloResult
from rigcal.montecarlo.pipelines import QUANTITIES
from rigcal.montecarlo.stats import convergence

HISTOGRAMS = ("Xc", "Yc", "Xp", "Yp", "Xcp", "Ycp")


def _histograms(result: MonteCarloResult, pipeline: str) -> bytes:
    from rigcal.report.figures import _fig, to_png  # matplotlib: only when a report is asked for

    x = result.samples[pipeline]
    names = result.quantities(pipeline)
    fig, axes = _fig((9.0, 5.2), nrows=2, ncols=3)
    for ax in np.ravel(axes)[len(_shown(result, pipeline)):]:
        ax.set_visible(False)
    for ax, q in zip(np.ravel(axes), _shown(result, pipeline)):
        v = x[:, names.index(q)]
        v = v[np.isfinite(v)]
        ax.hist(v, bins=40, density=True, color="#4477aa", alpha=0.8)
        if v.size > 1 and v.std() > 0:
            g = np.linspace(v.min(), v.max(), 200)
            m, s = v.mean(), v.std(ddof=1)
            ax.plot(g, np.exp(-0.5 * ((g - m) / s) ** 2) / (s * np.sqrt(2 * np.pi)), color="#cc3311")
        ax.set_title(f"{q} error" + (" [mm]" if names is QUANTITIES else ""), fontsize=9)
    what = "measurement errors" if names is QUANTITIES else "parameter errors"
    fig.suptitle(f"{pipeline}: {what} over {x.shape[0]} trials (red: normal fit)", fontsize=10)
    return to_png(fig)


def _shown(result: MonteCarloResult, pipeline: str) -> tuple[str, ...]:
    """The quantities plotted: the seed's measurement errors, or a calibration's first six parameters."""
    names = result.quantities(pipeline)
    return HISTOGRAMS if names is QUANTITIES else names[:6]


def _convergence(result: MonteCarloResult, pipeline: str) -> bytes:
    from rigcal.report.figures import _fig, to_png  # matplotlib: only when a report is asked for

    x = result.samples[pipeline]
    fig, ax = _fig((7.0, 4.0))
    names = result.quantities(pipeline)
    for q in _shown(result, pipeline):
        c = convergence(x[:, names.index(q)])
        final = c["std"][-1]
        if final and np.isfinite(final) and final > 0:
            ax.plot(c["n"], np.array(c["std"]) / final, marker="o", ms=3, label=q)
    ax.set_xscale("log")
    ax.axhline(1.0, color="grey", lw=0.8)
    ax.set_xlabel("trials")
    ax.set_ylabel("std / std of all trials")
    ax.set_title(f"{pipeline}: convergence of the standard deviations", fontsize=10)
    ax.legend(fontsize=8, ncol=3)
    return to_png(fig)


def write_montecarlo_report(result: MonteCarloResult, path: str | Path, overwrite: bool = False) -> Path:
    from rigcal.report.html import CSS, esc, img, table  # with the figures (matplotlib)

    doc = result.to_json()
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>rigcal Monte Carlo</title><style>{CSS}"
             f"</style></head><body><h1>Monte Carlo: {result.trials} trials per pipeline, seed {result.seed}</h1>",
             f"<p>Pixel noise {result.scenario.pixel_sigma:g} px; perturbations (2 sigma, relative): "
             f"{esc({p: v for p, v in result.scenario.perturb.items()})}.</p>"]
    for p, e in doc["pipelines"].items():
        rows = []
        for q, v in e["quantities"].items():
            rows.append([esc(q)] + [("-" if v[k] is None else f"{v[k]:.4g}")
                                    for k in ("mean", "std", "first_order_std", "ad_statistic", "ad_p")])
        if "file" in e:
            parts.append(f"<h2>{esc(p)}</h2><p>{esc(e['file'])}: its own data re-simulated with "
                         f"{e['pixel_sigma']:.4g} px noise per axis; first order: its covariance.</p>")
        else:
            parts.append(f"<h2>{esc(p)}</h2>")
        parts.append(table(["quantity", "mean", "std", "first-order std", "A*^2", "p"], rows))
        if e["failed_trials"]:
            parts.append(f"<p>{e['failed_trials']} trials failed and are left out.</p>")
        parts.append(img(_histograms(result, p), f"histograms of the errors of {p}"))
        parts.append(img(_convergence(result, p), f"convergence of the standard deviations of {p}"))
    parts.append("</body></html>")
    return write_texts_atomic([(Path(path), "\n".join(parts) + "\n")], overwrite=overwrite)[0]
