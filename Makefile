# Two entry points (see README): `make grade` and `make test`. Both set everything up first.
VENV ?= .venv
PY := $(VENV)/bin/python
# On the development/CI machines a CPU build of torch 2.13.0 lies on disk; pin to it there only.
CONSTRAINTS := $(if $(wildcard /opt/wheels/torch-2.13.0+cpu-*),-c constraints/this-machine.txt)
export SDL_VIDEODRIVER ?= dummy
export MPLBACKEND ?= Agg

.PHONY: setup grade test check lint format clean bench

setup: $(VENV)/.installed
	@command -v bwrap >/dev/null 2>&1 || echo "NOTE: bubblewrap is not installed: the grader will fall back to weaker isolation. Install it: sudo apt-get install bubblewrap (Debian/Ubuntu), sudo dnf install bubblewrap (Fedora)."

$(VENV)/.installed: pyproject.toml constraints/this-machine.txt
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet $(CONSTRAINTS) -e '.[test]'
	touch $@

grade: setup
	$(PY) -m grader grade solutions/lab3_solution.ipynb --json videos/solution-report.json

test: setup
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m grader build --check
	@# Three workers on two cores: many tests' kernels wait out the limits they run into on
	@# purpose; worksteal keeps the long tests from ending the run alone. The browser tests
	@# (JupyterLab, Chromium, a full-mode kernel) run among the rest: their waits overlap the others'.
	@# Bytecode is written (to the ignored __pycache__ folders) even where PYTHONDONTWRITEBYTECODE
	@# is set: else every grader, batch, forkserver and zygote process compiles the grader again.
	env -u PYTHONDONTWRITEBYTECODE $(PY) -m pytest -n 3 --dist worksteal

# The fast loop while changing the code (under 30 s here): the linters, the up-to-date check and
# the tests that start no kernel, grader process or browser (those are marked: see pyproject.toml).
check: setup
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m grader build --check
	GRADER_ZYGOTE=off $(PY) -m pytest -n 2 -q -m "not kernel and not browser and not slow"

# How fast grading is (issue 31): grade against a bare notebook run, phase by phase, and a batch of
# 40 at -j 2; its last line has the two figures. (make test runs its quick mode: tests/test_bench_guard.py)
bench: setup
	$(PY) benchmarks/whole_process.py

lint: setup
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

format: setup
	$(PY) -m ruff format .
	$(PY) -m ruff check --fix .

clean:
	rm -rf $(VENV) videos/*/ .pytest_cache
