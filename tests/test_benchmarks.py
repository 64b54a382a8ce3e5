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
    # the whole-process, scale and in-process sections (benchmarks/bench_process.py) come with it
    for marker in ("<!-- bench_process:start -->", "<!-- bench_scale:start -->", "<!-- bench_inprocess:start -->"):
        assert marker in text
    assert "rigcal / OpenCV" in text and "one LM iteration (ms)" in text and "default / OpenCV" in text


def test_detect_benchmark_quick_run_writes_its_section(tmp_path):
    out = tmp_path / "B.md"
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_detect.py"), "--quick", "--out", str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    text = out.read_text()
    assert "<!-- bench_detect:start -->" in text and "speed-up" in text


def test_small_batch_benchmark_writes_its_block_inside_the_detection_section(tmp_path):
    import importlib.util

    out = tmp_path / "B.md"
    out.write_text("# Benchmarks\n\n<!-- bench_detect:start -->\n## Detection\nold\n<!-- bench_detect:end -->\n\n"
                   "## Other section\nkept\n")
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_small_batch.py"), "--quick", "--out",
                        str(out)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    text = out.read_text()
    assert "kept" in text and "in-process (small batch)" in text and "--workers 1" in text
    a, b = text.find("<!-- bench_small_batch:start -->"), text.find("<!-- bench_small_batch:end -->")
    assert text.find("<!-- bench_detect:start -->") < a < b < text.find("<!-- bench_detect:end -->")
    # bench_detect rewriting its section keeps the block
    sys.path.insert(0, str(ROOT / "benchmarks"))
    spec = importlib.util.spec_from_file_location("bench_detect_under_test", ROOT / "benchmarks" / "bench_detect.py")
    bench_detect = sys.modules[spec.name] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench_detect)
    bench_detect.write_section(out, "## Detection\nnew\n")
    again = out.read_text()
    assert "new" in again and "old" not in again and "kept" in again
    assert again.count("<!-- bench_small_batch:start -->") == 1 and "in-process (small batch)" in again
    assert again.find("<!-- bench_small_batch:end -->") < again.find("<!-- bench_detect:end -->")

