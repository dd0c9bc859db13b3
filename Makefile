# Two entry points (README quick start): `make serve` and `make test`.
# Both install what they need first; re-running skips what is already installed.
# `make doctor` lists what this machine has and lacks, with the command that installs it.
REQUIRED_PYTHON := 3.11
# python3.11 on PATH, else python3; either way it must be Python 3.11 (pyproject's
# requires-python), else install stops with one line. PYTHON=/path/to/python3.11 chooses one.
PYTHON ?= $(shell command -v python$(REQUIRED_PYTHON) || command -v python3)
# The package index torch comes from. Empty: PyPI, whose torch on Linux x86-64 is the CUDA build
# (it pulls NVIDIA's CUDA libraries, several GB). https://download.pytorch.org/whl/cpu: the
# CPU-only build, as the Dockerfile's build argument of the same name.
TORCH_INDEX_URL ?=
TORCH_REQUIREMENT := $(shell sed -n 's/^ *"\(torch==[^"]*\)",.*/\1/p' pyproject.toml)
VENV := .venv
BIN := $(VENV)/bin
# The Python .venv was built with (empty: no .venv). Another one than REQUIRED_PYTHON makes
# the install target run again, and it rebuilds .venv.
VENV_PYTHON := $(shell $(BIN)/python -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null)

.PHONY: install system-deps doctor serve test test-quick screenshots lint bench
ifneq ($(VENV_PYTHON),$(REQUIRED_PYTHON))
.PHONY: $(VENV)/.installed
endif

install: $(VENV)/.installed node_modules/.installed

$(VENV)/.installed: pyproject.toml
	@bash .ci/check-python.sh '$(PYTHON)' $(REQUIRED_PYTHON)
	@if [ -n '$(VENV_PYTHON)' ] && [ '$(VENV_PYTHON)' != '$(REQUIRED_PYTHON)' ]; then \
		echo 'install: $(VENV) was built with Python $(VENV_PYTHON); rebuilding it with Python $(REQUIRED_PYTHON) ($(PYTHON))'; \
		rm -rf $(VENV); \
	fi
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(if $(TORCH_INDEX_URL),$(BIN)/python -m pip install -q --index-url '$(TORCH_INDEX_URL)' '$(TORCH_REQUIREMENT)')
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $@

# Biome, the frontend's formatter and linter, at package-lock.json's version. Without npm this
# only says so (tests/test_frontend_lint.py then skips, or fails with CI set).
node_modules/.installed: package.json package-lock.json
	@if command -v npm >/dev/null 2>&1; then \
		npm ci --no-audit --no-fund --loglevel=error && touch $@; \
	else echo 'install: npm not found; Biome (frontend lint) is not installed' >&2; fi

# Debian's postgresql, chromium and gcc (.ci/system-packages.sh says which tests need each).
system-deps:
	bash .ci/system-deps.sh

# What this machine has and lacks (exit 1 only for what make serve needs).
doctor:
	@bash .ci/doctor.sh '$(PYTHON)' $(REQUIRED_PYTHON) $(VENV)

serve: install
	$(BIN)/empc serve

# pytest exit 5 means no test was collected: a failure here, never a pass. The suite runs in
# TEST_PROCESSES pytest-xdist processes (2: this project's CI machines have 2 cores), one test
# file per process at a time (--dist loadfile: a file's module fixtures start once), in the
# collection order tests/conftest.py sets (longest files first; xdist would otherwise hand out
# the files with the most tests first). The 30 slowest tests are listed at the end (budget: the
# whole suite well under 20 minutes).
TEST_PROCESSES ?= 2
NO_TESTS_FAIL = status=$$?; \
	if [ $$status -eq 5 ]; then echo 'pytest collected no tests' >&2; exit 1; fi; exit $$status
test: install system-deps
	$(BIN)/python -m pytest -n $(TEST_PROCESSES) --dist loadfile --no-loadscope-reorder \
		--durations=30; $(NO_TESTS_FAIL)

# The inner loop (docs/contributing.md): the suite without the slow files (tests/conftest.py marks
# its LONGEST_FILES slow) and without the browser tests. `make test` stays the whole suite.
QUICK_MARKERS := not slow and not browser
test-quick: install
	$(BIN)/python -m pytest -n $(TEST_PROCESSES) --dist loadfile -m '$(QUICK_MARKERS)' \
		--durations=10 -q; $(NO_TESTS_FAIL)

# Refresh the README's screenshots (docs/screenshots/*.png) on purpose: runs only the browser
# tests marked readme_screenshots. `make test` writes screenshots to test-artifacts/ only.
screenshots: install system-deps
	EMPC_README_SCREENSHOT_DIR=docs/screenshots $(BIN)/python -m pytest tests/browser \
		-m readme_screenshots -x -q

# Exactly the checks of tests/test_code_quality.py and tests/test_frontend_lint.py (tests/lint.py).
lint: install
	$(BIN)/python -m tests.lint

# The quick benchmarks, one after another (each writes its table under docs/bench/); the
# training benchmark and the soak test take long: run them on their own (docs/contributing.md).
bench: install
	$(BIN)/python bench/nmpc_bench.py
	$(BIN)/python bench/queue_bench.py
	$(BIN)/python bench/api_bench.py
