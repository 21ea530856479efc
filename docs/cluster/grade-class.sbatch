#!/bin/bash
# Grade a class on a Slurm cluster: each task of the array grades its part of the class (the task's
# index and the array's size are the part: `batch` reads SLURM_ARRAY_TASK_ID and
# SLURM_ARRAY_TASK_COUNT), into OUT/shard-K-of-N/. When every task has ended, one merge writes
# what a single `batch` writes in OUT (docs/ta-guide.md, "Grading on a cluster"):
#
#   sbatch --array=0-49 docs/cluster/grade-class.sbatch CLASS_DIR OUT_DIR [batch options]
#   .venv/bin/python -m grader merge OUT_DIR          # after the array (merge --status: progress)
#
# Run it from the kit's checkout (after `make setup`), on a file system every node sees. A task
# that finds its part graded already (a rerun, a requeue) skips what is up to date.
#SBATCH --job-name=grade-class
#SBATCH --cpus-per-task=2
#SBATCH --mem=10G
#SBATCH --time=02:00:00
#SBATCH --output=grade-class-%A_%a.log
set -euo pipefail
usage="usage: sbatch --array=0-<N-1> grade-class.sbatch CLASS_DIR OUT_DIR [batch options]"
class=${1:?$usage}
out=${2:?$usage}
shift 2
kit=${KIT:-${SLURM_SUBMIT_DIR:-$PWD}}  # the kit's checkout, where `make setup` made .venv
python=${PYTHON:-$kit/.venv/bin/python}
lab=(${LAB:+--lab "$LAB"})  # another lab than Lab 3: its module, or its folder
cd "$kit"
# One submission per core the task was given; each grading holds at most its memory limit (4 GiB
# by default: --mem above is two of them and a margin).
exec "$python" -m grader "${lab[@]}" batch "$class" --out "$out" -j "${SLURM_CPUS_PER_TASK:-1}" "$@"
