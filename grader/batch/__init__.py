"""Grade many submissions: each in its own `python -m grader grade` process, N at a time.

A grader that crashes, hangs or is killed costs only its own submission, which still gets a report
(every question at 0, `execution.status` "grader_error", or "timeout" for one that ran past the
batch's time: the grader's own failure, never the submission's). Beside each report a small `.meta.json`
records the grader version, the mode and the notebook's sha256: a later batch skips submissions
whose meta still matches, except those whose report the batch had to write itself (tried again).
The meta is written last, so a run cut short never looks finished.

After grading, the batch writes `gradebook.csv` (re-applying the TA's last merged scores of the
written answers, `manual-scores.merged.csv`), the written answers' reading pages (`answers/`) and,
when it is missing, `manual-scores.csv`; a TA's existing one only gains rows for new submissions.

One module per job: `discovery` (finding submissions, naming their outputs), `resume` (the meta
beside each report), `workers` (running the graders, through a preloaded forkserver, and the report
for one that left none), `stamp` (each report's students, time and late penalty), `gradebook`
(`gradebook.csv`, the class, a graded folder read back), `answers` (the written answers' pages and
`manual-scores.csv`), `overview` (`index.html`), `similarity`, `shards` (`--shard`, the merge) and
`run` (`BatchConfig`, the real worker's `grade_command`, `run_batch`). What the
rest of the grader uses is imported from here.

Importing it skips the slow optional imports (`grader.execution.imports`), as the command line
does: the workers' forkserver imports `grader.batch.workers` first, and a TA's script may import
the batch before anything else of the grader.
"""

from grader.execution.imports import skip_slow_optional_imports

skip_slow_optional_imports()  # before grader.pipeline imports nbformat
# ruff: noqa: E402 (the imports below come after that call on purpose)

from grader.atomic import write_atomically
from grader.batch.answers import graded_answers, solution_specs, write_answer_outputs
from grader.batch.discovery import Submission, discover, output_stem, page_of
from grader.batch.gradebook import (
    GRADEBOOK,
    current_reports,
    gradebook_columns,
    gradebook_row,
    graded_folder,
    left_the_class,
    saved_scores,
    write_class,
    write_gradebook,
    write_gradebook_rows,
)
from grader.batch.resume import is_up_to_date, notebook_digest
from grader.batch.run import (
    BatchConfig,
    BatchSummary,
    Command,
    Outcome,
    grade_command,
    grade_one,
    run_batch,
)
from grader.batch.workers import (
    FORKSERVER_LOST,
    PRELOAD,
    STOP_GRACE,
    Workers,
    available_cores,
    worker_environment,
)
from grader.execution.limits import TIMEOUT_MARGIN

__all__ = [
    "FORKSERVER_LOST",
    "GRADEBOOK",
    "PRELOAD",
    "STOP_GRACE",
    "TIMEOUT_MARGIN",
    "BatchConfig",
    "BatchSummary",
    "Command",
    "Outcome",
    "Submission",
    "Workers",
    "available_cores",
    "current_reports",
    "discover",
    "grade_command",
    "grade_one",
    "graded_answers",
    "graded_folder",
    "left_the_class",
    "gradebook_columns",
    "gradebook_row",
    "is_up_to_date",
    "notebook_digest",
    "output_stem",
    "page_of",
    "run_batch",
    "saved_scores",
    "solution_specs",
    "worker_environment",
    "write_answer_outputs",
    "write_atomically",
    "write_gradebook",
    "write_class",
    "write_gradebook_rows",
]
