"""Fixtures shared by the test files: the rigcal command (in this process and as a subprocess) and
simulated scenes that several tests read.

Session-scoped fixtures are built once per test run and handed to every test that asks: treat what
they return as read-only (write outputs into the test's own ``tmp_path``).

Markers: ``slow`` marks the statistical tests (many seeds, re-calibrations, Monte Carlo, the
Cramér–Rao checks), the whole programs run in their own process (the rigcal command through
:func:`rigcal_process`, the benchmark scripts, Dask clusters, a browser) and the real image sets;
``make test`` runs everything, ``make test-fast`` (``pytest -m "not slow"``) the rest, in well under
a minute, for the edit loop.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Callable

import pytest
from click.testing import Result
from typer.testing import CliRunner

from rigcal.cli.app import app
from rigcal.simulate import simulate_scene, write_scene


@pytest.fixture(scope="session")
def cli() -> Callable[..., Result]:
    """``cli("calibrate", folder, "--out", path)``: run the rigcal command in this process.

    The arguments are passed through ``str``; the result has ``exit_code``, ``stdout``, ``stderr``
    and ``output``.  Exits (any code) are results; any other exception propagates, so a traceback
    is a test failure and never an exit code that happens to match.
    """
    runner = CliRunner()

    def run(*args: object) -> Result:
        return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)

    return run


@pytest.fixture(scope="session")
def rigcal_process() -> Callable[..., subprocess.CompletedProcess]:
    """``rigcal_process("simulate", folder, ...)``: run ``python -m rigcal.cli`` as a real process.

    For what only a separate process shows: the installed entry point, exit codes through the OS,
    what reaches stderr, worker processes.  ``cwd`` sets the working folder, ``columns`` the terminal
    width rich formats for (default 120).
    """

    def run(*args: object, cwd: str | Path | None = None, columns: int = 120) -> subprocess.CompletedProcess:
        env = dict(os.environ, COLUMNS=str(columns))
        return subprocess.run([sys.executable, "-m", "rigcal.cli", *map(str, args)], capture_output=True,
                              text=True, cwd=cwd, env=env, timeout=300)

    return run


@pytest.fixture(scope="session")
def robot_scene(tmp_path_factory):
    """An eye-in-hand robot scene written as .pts files: ``(folder, dataset, truth)``.

    One camera, 12 stations, 0.3 px pixel noise (the simulator's default), robot readings with
    0.3 mm / 0.03 deg noise per axis, seed 21.
    """
    folder = tmp_path_factory.mktemp("robot_scene")
    ds, truth = simulate_scene(n_stations=12, robot=True, tcp_sigma_mm=0.3, tcp_sigma_deg=0.03, seed=21)
    write_scene(folder, ds, truth)
    return folder, ds, truth


@pytest.fixture(scope="session")
def robot_scene_stage1(robot_scene, cli, tmp_path_factory) -> Path:
    """``rigcal calibrate`` of :func:`robot_scene` (Stage 1 only) saved as rigcal JSON: the file's path."""
    out = tmp_path_factory.mktemp("robot_stage1") / "s1.json"
    r = cli("calibrate", robot_scene[0], "--out", out)
    assert r.exit_code == 0, r.output
    return out


@pytest.fixture(scope="session")
def no_robot_scene(tmp_path_factory):
    """A one-camera scene without robot poses (8 stations, seed 3) as .pts files: ``(folder, dataset, truth)``."""
    folder = tmp_path_factory.mktemp("no_robot_scene")
    ds, truth = simulate_scene(n_stations=8, seed=3)
    write_scene(folder, ds, truth)
    return folder, ds, truth
