"""The project's corpus of malformed and adversarial inputs (issue 11 b): every case ends in its exit
code with one line naming the file, in time, and writes nothing (see ``tests/corpus``).

The cases run in this process (the command through typer's runner, exceptions not caught: a
traceback fails the test); what only a real process shows (signals, what reaches the OS's stderr)
is in ``test_hostile_input.py``.
"""

from __future__ import annotations

import fnmatch
import hashlib
import shutil
import signal
from pathlib import Path

import pytest
from corpus.base import build_base
from corpus.cases import CASES, Case
from typer.testing import CliRunner

from rigcal.cli.app import app

#: a case that takes longer hangs (the issue's limit)
TIME_LIMIT_S = 60


@pytest.fixture(scope="session")
def pristine(tmp_path_factory) -> Path:
    return build_base(tmp_path_factory.mktemp("corpus") / "base")


def snapshot(folder: Path) -> dict[str, str]:
    """Every entry under ``folder`` (hidden ones too, links not followed): relative path -> content hash."""
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        if p.is_symlink():
            out[rel] = "link:" + str(p.readlink())
        elif p.is_dir():
            out[rel] = "dir"
        else:
            out[rel] = hashlib.sha1(p.read_bytes()).hexdigest()
    return out


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang(f"the case ran for more than {TIME_LIMIT_S} s")


def run_case(case: Case, folder: Path):
    for rel, op in case.edits:
        op(folder / rel)
    before = snapshot(folder)
    argv = [a.replace("{d}", str(folder)) for a in case.argv]
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(TIME_LIMIT_S)
    try:
        result = CliRunner().invoke(app, argv, catch_exceptions=False)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    return before, snapshot(folder), result


def test_the_corpus_is_large_and_covers_every_reader_and_command():
    groups = {c.group for c in CASES}
    commands = {c.argv[0] for c in CASES}
    assert len(CASES) >= 300
    assert {"pts", "result json", "opencv yaml", "opencv json", "mrcal", "kalibr", "ros", "par", "bouguet",
            "poses", "poses yaml", "images", "pattern", "options", "outputs"} <= groups
    assert {"calibrate", "handeye", "detect", "refine", "simulate", "export", "uncertainty", "diff",
            "crossvalidate", "report"} <= commands
    assert len({c.id for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_corpus_case(case: Case, pristine: Path, tmp_path: Path):
    folder = tmp_path / "d"
    shutil.copytree(pristine, folder, symlinks=True)
    before, after, r = run_case(case, folder)
    err_lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.exit_code == case.code, f"exit {r.exit_code}, expected {case.code}\n{r.stdout[-1500:]}\n{r.stderr}"
    assert "Traceback" not in r.output
    # stderr: rigcal's own lines only (no numpy, OpenCV or libpng noise); warnings may come before an error
    assert all(ln.startswith(("warning: ", "error: ")) for ln in err_lines), r.stderr
    if case.code != 0:
        errors = [ln for ln in err_lines if ln.startswith("error: ")]
        assert len(errors) == 1 and err_lines[-1] == errors[0], r.stderr
        line = errors[0]
        if case.named:
            assert case.named in line, f"the message does not name {case.named}: {line}"
        for s in case.says:
            assert s in line, f"{s!r} not in: {line}"
        assert ".tmp" not in line
        assert after == before, "a refused case changed the folder"
    else:
        changed = {k for k in set(before) | set(after) if before.get(k) != after.get(k)}
        unexpected = {k for k in changed if not any(fnmatch.fnmatch(k, w) for w in case.writes)}
        assert not unexpected, f"changed {sorted(unexpected)}, expected only {case.writes}"
        for w in case.writes:
            assert any(fnmatch.fnmatch(k, w) for k in changed), f"nothing written for {w}"
        flat = " ".join(r.output.split())           # a console narrower than the line wraps it
        for s in case.warns:
            assert " ".join(s.split()) in flat, f"the output does not say {s!r}: {r.output[-2000:]}"
