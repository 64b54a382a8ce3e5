"""Start-up (issue 12, point 5): `rigcal --help` and a calibrate of .pts files load none of the heavy
optional libraries (OpenCV, Dask, matplotlib, scipy's optimiser and Matlab reader)."""

import ast
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow          # real processes

HEAVY = ("cv2", "dask", "distributed", "matplotlib", "scipy.optimize", "scipy.io")

PROBE = """
import atexit, sys
atexit.register(lambda: print("LOADED", [m for m in {heavy!r} if m in sys.modules], file=sys.stderr))
sys.argv = ["rigcal"] + {args!r}
from rigcal.cli.app import main
main()
"""


def _loaded(args: list[str]) -> list[str]:
    r = subprocess.run([sys.executable, "-c", PROBE.format(heavy=HEAVY, args=args)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    line = next(ln for ln in r.stderr.splitlines() if ln.startswith("LOADED"))
    return ast.literal_eval(line.split(" ", 1)[1])


def test_help_and_a_small_calibrate_load_no_heavy_library(tmp_path):
    from rigcal.simulate import simulate_scene, write_scene
    data, truth = simulate_scene(n_stations=5, seed=1)
    write_scene(tmp_path / "sim", data, truth)
    assert _loaded(["--help"]) == []
    assert _loaded(["calibrate", str(tmp_path / "sim"), "--out", str(tmp_path / "r.json")]) == []
    assert (tmp_path / "r.json").exists()
