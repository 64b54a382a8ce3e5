"""The README's Python snippet runs as written, and ``help(rigcal)`` lists the public API."""

from __future__ import annotations

import pydoc
import re
import subprocess
import sys
from pathlib import Path

import pytest

import rigcal

README = Path(__file__).resolve().parent.parent / "README.md"


def python_snippet() -> str:
    text = README.read_text()
    start = text.index("From Python")
    m = re.search(r"```python\n(.*?)```", text[start:], re.S)
    assert m, "the README's Python section has no ```python block"
    return m.group(1)


@pytest.mark.slow
def test_readme_python_snippet_runs_as_written(tmp_path):
    # the snippet reads the scene that the README's `rigcal simulate sim/ ...` line writes
    sim = subprocess.run([sys.executable, "-m", "rigcal.cli", "simulate", "sim/", "--cameras", "2", "--stations",
                          "20", "--outliers", "0.02"], cwd=tmp_path, capture_output=True, text=True)
    assert sim.returncode == 0, sim.stderr
    run = subprocess.run([sys.executable, "-c", python_snippet()], cwd=tmp_path, capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    assert lines[0].startswith("['shot0', 'shot1', 'shot2']")           # the .pts files' own names
    assert "['01', '02', '03']" in run.stdout                           # the images' keys
    assert lines[-1] == "True"
    assert (tmp_path / "result.json").is_file() and (tmp_path / "stereo.yml").read_text().startswith("%YAML:1.0")


@pytest.mark.slow
def test_help_lists_the_facade():
    text = pydoc.render_doc(rigcal, renderer=pydoc.plaintext)
    for name in ("read_dataset", "load", "detect_images", "calibrate", "calibrate_handeye", "projection_std",
                 "diff_models", "export", "simulate_scene", "Calibration", "CameraModel", "Dataset", "Station",
                 "HandEyeResult", "Stage1Options", "RigcalError"):
        assert name in rigcal.__all__
        assert re.search(rf"\b{name}\b", text), name
    assert 15 <= len(rigcal.__all__) <= 30
    # help() from a fresh interpreter, as a user types it
    out = subprocess.run([sys.executable, "-c", "import rigcal; help(rigcal)"], capture_output=True, text=True,
                         env={"PAGER": "cat", "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0 and "calibrate_handeye" in out.stdout and "RigcalError" in out.stdout
