# Two entry points for a fresh machine with only Python >= 3.11:
#   make demo   set up .venv and run the main job on the embedded default
#   make test   set up .venv and run the default test suite
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
STAMP   = $(VENV)/.installed-stamp

.PHONY: setup demo test test-slow lint bench clean

setup: $(STAMP)

# torch is installed first and pinned: that pin is a CPU build found on this
# machine's disk; an unpinned torch would pull a multi-GB CUDA build.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/duo run --preset local --report --baseline random

# sim.warm compiles the simulator's kernels into numba's cache in parallel
# processes first (seconds when the cache is warm; on a fresh checkout it
# saves the serial compilation the tests would otherwise pay one by one).
# The suite then runs on two pytest-xdist workers, a test file per worker
# at a time (module fixtures are built once). Two files run on their own
# after it: the schemathesis file (its generated cases share one test id,
# and xdist reports, and may run, only one case per id) and the abuse tests,
# whose latency bounds (health under 100 ms while 2,000 slow clients are
# held) measure the server, not a second test file sharing the two cores.
# TEST_WORKERS=0 runs everything serially.
TEST_WORKERS ?= 2
FUZZ := tests/api/test_schema_fuzz.py
ALONE := tests/api/test_http_abuse.py
test: $(STAMP)
	$(BIN)/python -m sim.warm --jobs 2
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadfile --ignore=$(FUZZ) --ignore=$(ALONE)
	$(BIN)/python -m pytest $(ALONE) $(FUZZ)

test-slow: $(STAMP)
	$(BIN)/python -m pytest -m slow

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) .pytest_cache
