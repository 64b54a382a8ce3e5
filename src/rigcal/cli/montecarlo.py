"""``rigcal montecarlo SCENARIO.toml``: Monte Carlo propagation of calibration uncertainty through the
camera-projector pipelines of seed 001, or through a user's own calibration, on Dask (docs/montecarlo.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich import box
from rich.table import Table

from rigcal.cli._common import check_outputs, check_workers, console, exit_on_error, fail, say


def montecarlo_command(
    scenario: Path = typer.Argument(..., help="SCENARIO.toml: pipelines (dlc-dlc, tsai-dlc, zhang-dlc; calibration: "
                                              "your own result file), perturbations, trials, seed."),
    trials: Optional[int] = typer.Option(None, "--trials", help="Trials per pipeline (default: the scenario's)."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Random seed (default: the scenario's)."),
    workers: Optional[int] = typer.Option(None, "--workers", help="Local worker processes (default: this process "
                                                                  "for a small run, one per CPU for a large one)."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Address of a running Dask scheduler."),
    out: Optional[Path] = typer.Option(None, "--out", help="mc.json: per pipeline and quantity mean, std, "
                                                           "Anderson-Darling statistic and p, first-order std."),
    report: Optional[Path] = typer.Option(None, "--report", help="Also an HTML report: histograms, convergence."),
    no_first_order: bool = typer.Option(False, "--no-first-order", help="Skip the first-order propagation."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing output files."),
) -> None:
    """Run the scenario's Monte Carlo trials; print the seed's tables with the first-order figures beside."""
    from rigcal.montecarlo.engine import run_montecarlo
    from rigcal.montecarlo.scenario import read_scenario
    from rigcal.result import write_json_atomic

    if trials is not None and trials < 2:
        raise fail(f"--trials must be at least 2, got {trials}")
    if seed is not None and seed < 0:
        raise fail(f"--seed must be >= 0, got {seed}")
    check_workers(workers, scheduler)
    check_outputs([("--out", out), ("--report", report)], [scenario], overwrite)
    with exit_on_error():
        sc = read_scenario(scenario)
        result = run_montecarlo(sc, trials, seed, workers, scheduler, with_first_order=not no_first_order)
    doc = result.to_json()
    # one table per set of quantities: the seed's pipelines share theirs, a calibration has its own
    groups: dict[tuple[str, ...], list[str]] = {}
    for p, e in doc["pipelines"].items():
        groups.setdefault(tuple(e["quantities"]), []).append(p)
    for names, pipes in groups.items():
        units = ("target units, degrees, the model's own" if pipes == ["calibration"] else "mm, degrees")
        table = Table(box=box.SIMPLE_HEAVY, title=f"{result.trials} trials per pipeline, seed {result.seed} "
                                                  f"({units}; mean, std, first-order std, Anderson-Darling p)")
        table.add_column("quantity")
        for p in pipes:
            table.add_column(p, justify="right")
        for q in names:
            cells = []
            for p in pipes:
                v = doc["pipelines"][p]["quantities"][q]
                fo = v["first_order_std"]
                cells.append(f"{_g(v['mean'])} ± {_g(v['std'])}" + (f" ({_g(fo)})" if fo is not None else "")
                             + f" p={_g(v['ad_p'], 2)}")
            table.add_row(q, *cells)
        console.print(table)
    for p, e in doc["pipelines"].items():
        if e["failed_trials"]:
            say(f"{p}: {e['failed_trials']} of {result.trials} trials failed (left out of the statistics)")
    info = result.batch
    say(f"{result.seconds:.1f} s" + (f" ({info.mode}, {info.workers} worker(s))" if info is not None else ""))
    with exit_on_error():
        if out is not None:
            write_json_atomic(out, doc, overwrite)
            say(f"wrote {out}")
        if report is not None:
            from rigcal.montecarlo.report import write_montecarlo_report  # matplotlib: only for a report
            say(f"wrote {write_montecarlo_report(result, report, overwrite)}")


def _g(x, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}g}"


def register(app: typer.Typer) -> None:
    app.command("montecarlo")(montecarlo_command)
