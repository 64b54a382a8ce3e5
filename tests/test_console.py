"""What the terminal shows: piped output keeps one table row per line, and text that looks like rich
markup (``[px]``) is printed as it is."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from rigcal.simulate import simulate_scene, write_scene


@pytest.mark.slow
def test_piped_tables_do_not_wrap_and_keep_their_brackets(tmp_path):
    data, truth = simulate_scene(n_stations=6, n_cameras=3, seed=5)
    write_scene(tmp_path / "sim", data, truth)
    env = {k: v for k, v in os.environ.items() if k != "COLUMNS"}          # a pipe, no terminal width
    r = subprocess.run([sys.executable, "-m", "rigcal.cli", "calibrate", str(tmp_path / "sim"), "--no-reject"],
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    rows = [ln for ln in r.stdout.splitlines() if ln.startswith("│ fx ")]
    assert len(rows) == 1 and rows[0].count("│") == 8 and rows[0].rstrip().endswith("│")   # 3 cameras, one line
    assert "RMS residual [px]" in r.stdout and "rotation vector [deg]" in r.stdout
    assert max(len(ln) for ln in r.stdout.splitlines()) > 80                 # wider than rich's 80 default
