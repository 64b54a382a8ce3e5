"""The benchmark scripts keep working (a smoke run; the figures themselves live in BENCHMARKS.md)."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# whole benchmark scripts, each in its own process
pytestmark = pytest.mark.slow


def test_stage1_benchmark_quick_run_writes_its_section(tmp_path):
    out = tmp_path / "B.md"
    out.write_text("# Benchmarks\n\n## Other section\nkept\n")
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_stage1.py"), "--quick", "--out", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    text = out.read_text()
    assert "kept" in text and "<!-- bench_stage1:start -->" in text and "rigcal / calibrateCamera" in text


def test_detect_benchmark_quick_run_writes_its_section(tmp_path):
    out = tmp_path / "B.md"
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_detect.py"), "--quick", "--out", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    text = out.read_text()
    assert "<!-- bench_detect:start -->" in text and "speed-up" in text
