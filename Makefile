# rescuemap: every target sets up what it needs on a fresh machine.
PY      ?= python3
VENV    := .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
# Debian packages: headless Chromium for the viewer tests, EGL/OSMesa for MuJoCo's offscreen renderer.
APT_PKGS := chromium libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1 libopengl0 libosmesa6

LOCK    := requirements.lock
# The platform the lock is resolved for (the README's: CPython >= 3.11 on Linux x86-64).
LOCK_PY := 3.11
LOCK_PLATFORM := x86_64-manylinux_2_28

.PHONY: demo test test-fast test-latest fuzz bench lint lock system-deps clean

# .venv holds exactly the locked versions: installed from the lock, then the project itself without resolving
# again (no build isolation: setuptools and wheel are in the lock too). Rebuilt when the lock or pyproject changes.
$(STAMP): pyproject.toml $(LOCK)
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --no-deps -r $(LOCK)
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	$(BIN)/python -m pip check
	touch $(STAMP)

# Refreshes the lock: the newest releases that pyproject.toml allows, for the platform above. Run
# `make test-latest` first: it shows what would change and whether the tests still pass with it.
lock:
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	test -x $(BIN)/uv || $(BIN)/python -m pip install --quiet uv
	$(BIN)/uv pip compile pyproject.toml --all-extras --upgrade --quiet \
	  --python-version $(LOCK_PY) --python-platform $(LOCK_PLATFORM) \
	  --custom-compile-command "make lock" -o $(LOCK)

# An early warning for new releases: a throw-away venv from pyproject.toml alone (no lock), the fast tests run
# there, and the packages whose versions differ from the lock. Not part of CI; it never changes .venv or the lock.
test-latest: $(STAMP) system-deps
	$(BIN)/python tools/latest.py --lock $(LOCK)

# Installs the Debian packages above when one is missing (needs root, as on CI and the dev machines).
system-deps:
	@missing=""; for p in $(APT_PKGS); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    echo "installing Debian packages:$$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; \
	  else echo "missing Debian packages (install them as root):$$missing"; fi; \
	fi

demo: $(STAMP) system-deps
	$(BIN)/rescuemap demo --out out/demo

# The suite on TEST_WORKERS processes (pytest-xdist; CI's machine has 2 cores), a test module to one worker at a
# time: its module fixtures (an experiment run, a browser, a Dask cluster) are built once. The modules go out in
# the order tests/conftest.py gives them, the slow ones first (xdist's own order, the most tests first, would
# hand out the few long end-to-end modules last). TEST_WORKERS=0: one process, no xdist.
TEST_WORKERS ?= 2
PYTEST_N = $(if $(filter 0,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder)

test: $(STAMP) system-deps
	$(BIN)/python -m pytest -q $(PYTEST_N) --durations=15

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q $(PYTEST_N) -m "not slow"

# The parsers' fuzz campaign: the fuzz tests of `make test` (a few thousand cases) run 25 times over, with another
# seed; FUZZ_SEED picks it. A case that fails names its seed and number; it becomes a case of test_findings.
FUZZ_SCALE ?= 25
FUZZ_SEED  ?= 2026
fuzz: $(STAMP)
	RESCUEMAP_FUZZ_SCALE=$(FUZZ_SCALE) RESCUEMAP_FUZZ_SEED=$(FUZZ_SEED) $(BIN)/python -m pytest -q \
	  --timeout 3600 tests/fuzz

# BENCH_AGAINST: the commit measured beside today's code (default: benchmarks/baseline.rev; none to skip);
# BENCH_ROUNDS=K: alternate before/after K times, figures the medians (default 1).
bench: $(STAMP) system-deps
	$(BIN)/python -m benchmarks.run --out bench.json $(if $(BENCH_AGAINST),--against $(BENCH_AGAINST)) $(if $(BENCH_ROUNDS),--rounds $(BENCH_ROUNDS))

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks tools
	$(BIN)/ruff format --check src tests benchmarks tools
	$(BIN)/mypy
	$(BIN)/lint-imports

clean:
	rm -rf $(VENV) out bench.json .pytest_cache .mypy_cache .ruff_cache
