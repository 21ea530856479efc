#!/usr/bin/env bash
# Gradescope runs this once, as root, when it builds the autograder image (Ubuntu). The zip is
# unpacked in /autograder/source: install Python, a CPU build of torch, then the kit from there.
set -euxo pipefail

SOURCE=/autograder/source
VENV=/autograder/venv
export DEBIAN_FRONTEND=noninteractive
# The lab (grader-lab: a module, or a folder of the zip), for every grader command below.
LAB=$(cat "$SOURCE/grader-lab" 2>/dev/null || echo grader.labs.lab3)
[[ -d "$SOURCE/$LAB" ]] && LAB="$SOURCE/$LAB"

# 1. Python with venv and pip (Gradescope's Ubuntu images ship python3 without them), and
#    bubblewrap, the sandbox the grader tries first (where the container allows user namespaces).
apt-get update
apt-get install -y --no-install-recommends python3 python3-venv python3-pip bubblewrap
python3 -m venv "$VENV"
"$VENV/bin/python" -m pip install --upgrade pip

# 2. The versions the kit was tested with (tested-versions.txt, written by gradescope-zip from the
#    environment that built the zip): torch's CPU build first, from its own index (no CUDA: a
#    tenth of the download, and none of the address space a CUDA build reserves), then the kit
#    itself with the rest pinned alike. Editable, so the grader finds the reference solution in
#    $SOURCE/solutions. A report names any version that differs (environment.untested).
PINS="$SOURCE/tested-versions.txt"
TORCH=$(grep -E '^torch==' "$PINS" 2>/dev/null || echo torch)
"$VENV/bin/python" -m pip install "$TORCH" --index-url https://download.pytorch.org/whl/cpu
if [[ -s "$PINS" ]]; then
    "$VENV/bin/python" -m pip install -c "$PINS" -e "$SOURCE"
else
    "$VENV/bin/python" -m pip install -e "$SOURCE"
fi

# 3. The unprivileged user the student's notebook runs as (run_autograder passes --run-as student),
#    inside bubblewrap where it runs, else on its own. The grader (root) reads the reference
#    solution; the student's code may not.
id -u student >/dev/null 2>&1 || useradd --create-home --shell /usr/sbin/nologin student
SOLUTION=$("$VENV/bin/python" -c "import sys; from grader.model.lab import load_lab; print(load_lab(sys.argv[1]).solution_path)" "$LAB")
chmod -R go-rwx "$(dirname "$SOLUTION")"

# 4. Smoke test: the image must give the solution notebook full marks, or the build fails here.
#    This first grading also makes the kernels' warm home in root's cache (grader/execution/home.py:
#    matplotlib's font list), which every submission's kernel then starts with a copy of.
cd /autograder
export SDL_VIDEODRIVER=dummy MPLBACKEND=Agg
MAX=$("$VENV/bin/python" -c "import sys; from grader.model.lab import load_lab; print(load_lab(sys.argv[1]).max_score)" "$LAB")
"$VENV/bin/python" -m grader --lab "$LAB" grade "$SOLUTION" --run-as student --fail-under "$MAX"
