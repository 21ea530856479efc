# The course CI: on every push and pull request, the same checks as `make test`, then the solution
# notebook must get full marks from the grader, and the student kit is built for the TAs to hand out.
# A CPU build of torch keeps the install small.
name: lab

on:
  push:
  pull_request:

permissions:
  contents: read

concurrency:
  group: lab-${{ github.ref }}
  cancel-in-progress: true

jobs:
  test:
    runs-on: ubuntu-latest
    timeout-minutes: 45
    env:
      SDL_VIDEODRIVER: dummy
      MPLBACKEND: Agg
      PIP_DISABLE_PIP_VERSION_CHECK: "1"
    steps:
      - uses: actions/checkout@v4

      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
          cache: pip
          cache-dependency-path: pyproject.toml

      - name: Install bubblewrap, the kernels' sandbox
        run: |
          sudo apt-get update
          sudo apt-get install -y bubblewrap
          # Ubuntu 24.04 runners restrict unprivileged user namespaces, which bubblewrap needs.
          sudo sysctl -w kernel.apparmor_restrict_unprivileged_userns=0 || true

      - name: Install the kit with a CPU build of torch
        run: |
          python -m pip install --upgrade pip
          pip install torch --index-url https://download.pytorch.org/whl/cpu
          pip install -e '.[test]'

      - name: Lint
        run: |
          ruff check .
          ruff format --check .

      - name: The student notebook is up to date with the solution
        run: python -m grader build --check

      - name: Put the runner's Chrome and chromedriver on PATH, for the browser tests
        run: |
          # GitHub's Ubuntu images ship Google Chrome and a matching chromedriver in $CHROMEWEBDRIVER.
          [ -n "${CHROMEWEBDRIVER:-}" ] && echo "$CHROMEWEBDRIVER" >> "$GITHUB_PATH"
          google-chrome --version || true

      - name: Tests (the browser tests among them, in headless Chrome)
        run: python -m pytest -n 3 --dist worksteal

      - name: Keep the browser tests' screenshots
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: browser-screenshots
          path: tests/artifacts/browser/
          if-no-files-found: ignore

      - name: The solution notebook gets full marks
        run: |
          max_score=$(python -c "from grader.model.lab import load_lab; print(load_lab().max_score)")
          python -m grader grade solutions/lab3_solution.ipynb \
            --json solution-report.json --feedback solution-feedback.md \
            --fail-under "$max_score"

      - name: Keep the solution's report
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: solution-report
          path: |
            solution-report.json
            solution-feedback.md
          if-no-files-found: ignore

      - name: Build the student kit (what to hand students)
        run: python -m grader student-kit lab3-student-kit.zip

      - name: Keep the student kit
        uses: actions/upload-artifact@v4
        with:
          name: lab3-student-kit
          path: lab3-student-kit.zip
