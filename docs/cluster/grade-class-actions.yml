# Grade a class in GitHub Actions: a matrix of N grading jobs, each its part of the class, then a
# merge job over their artefacts. Copy it into a course repository's .github/workflows/ beside
# the kit (a checkout of it in kit/) and the class (submissions/), and run it by hand.
name: grade-class

on:
  workflow_dispatch:

jobs:
  grade:
    runs-on: ubuntu-latest
    timeout-minutes: 120
    strategy:
      fail-fast: false
      matrix:
        shard: [0, 1, 2, 3] # N = 4 parts: keep /4 below equal to the matrix's length
    env:
      SDL_VIDEODRIVER: dummy
      MPLBACKEND: Agg
    steps:
      - uses: actions/checkout@v4
      - name: The kit, as its README sets it up (torch's CPU build first)
        run: |
          sudo apt-get update && sudo apt-get install -y bubblewrap
          sudo sysctl -w kernel.apparmor_restrict_unprivileged_userns=0 || true
          python3 -m venv kit/.venv
          kit/.venv/bin/python -m pip install torch --index-url https://download.pytorch.org/whl/cpu
          make -C kit setup
      - name: Grade this job's part of the class
        run: kit/.venv/bin/python -m grader batch submissions/ --out graded/ --shard ${{ matrix.shard }}/4 -j 2
      - uses: actions/upload-artifact@v4
        with:
          name: graded-shard-${{ matrix.shard }}
          path: graded/

  merge:
    needs: grade
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/download-artifact@v4
        with:
          pattern: graded-shard-*
          path: graded/
          merge-multiple: true
      - name: The kit, as its README sets it up (torch's CPU build first)
        run: |
          python3 -m venv kit/.venv
          kit/.venv/bin/python -m pip install torch --index-url https://download.pytorch.org/whl/cpu
          make -C kit setup
      - name: Merge the parts into one gradebook
        run: kit/.venv/bin/python -m grader merge graded/
      - uses: actions/upload-artifact@v4
        with:
          name: gradebook
          path: graded/
