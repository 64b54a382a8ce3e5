# Two entry points that work on a fresh machine with only Python and make:
#   make demo   set up .venv (if missing) and run the main job on bundled data
#   make test   set up .venv (if missing) and run the test suite (make test-fast: without the slow tests)
PYTHON ?= python3
VENV   := .venv
STAMP  := $(VENV)/.rigcal-installed

.PHONY: demo test test-fast fuzz bench clean

$(STAMP): pyproject.toml
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install -q -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/rigcal demo

# two pytest workers (pytest-xdist): the suite is CPU-bound and CI has 2 cores; TEST_WORKERS=0 runs it serially.
# worksteal: an idle worker takes tests queued for the other, so the long statistical tests do not leave
# one core idle at the end (about 10 % of the wall time).
# The timing tests (speed against OpenCV, time budgets) run first, alone, on a quiet machine: nothing else
# runs beside them and no process the parallel part started (Dask workers, a browser) is still exiting.
TEST_WORKERS ?= 2
test: $(STAMP)
	$(VENV)/bin/python -m pytest -q -m timing
	$(VENV)/bin/python -m pytest -q -n $(TEST_WORKERS) --dist worksteal -m "not timing"

# the edit loop: everything but the tests marked slow (statistics over many seeds, subprocesses, real data)
test-fast: $(STAMP)
	$(VENV)/bin/python -m pytest -q -n $(TEST_WORKERS) --dist worksteal -m "not slow"

# every reader fed mutated files for about five minutes (make test runs 40 examples per reader)
fuzz: $(STAMP)
	RIGCAL_FUZZ_EXAMPLES=$${RIGCAL_FUZZ_EXAMPLES:-10000} $(VENV)/bin/python -m pytest -q tests/test_fuzz_readers.py

bench: $(STAMP)
	$(VENV)/bin/python benchmarks/bench_stage1.py
	$(VENV)/bin/python benchmarks/bench_detect.py
	$(VENV)/bin/python benchmarks/bench_handeye.py

clean:
	rm -rf $(VENV) demo-output
