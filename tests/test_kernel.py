"""grader.execution.kernel: a kernel that dies while starting is started again.

Kernels started at the same moment can pick the same free port, and one of them then exits with
"Address already in use" before it answers (jupyter_client#487): seen here as a submission graded
0 in a batch. Here the first kernels are shut down just before the client's first request, which
nbclient reports the same way ("Kernel died before replying to kernel_info").
"""

from __future__ import annotations

import nbformat
import pytest
from nbclient import NotebookClient
from nbclient.util import run_sync

from grader.execution import kernel as kernel_module
from grader.execution.config import ExecutionConfig
from grader.execution.kernel import KERNEL_START_ATTEMPTS
from grader.execution.manager import SandboxedKernelManager
from grader.execution.run import HUNG, run_submission

pytestmark = pytest.mark.kernel  # every test here starts kernels or grader processes


def kernels_dying_at_start(monkeypatch, deaths: int) -> list[int]:
    """The first `deaths` kernels die before they answer; the list counts the starts."""
    starts: list[int] = []
    original = NotebookClient.async_start_new_kernel_client

    async def start(self):
        starts.append(1)
        if len(starts) <= deaths:
            await self.km.shutdown_kernel(now=True)
        return await original(self)

    monkeypatch.setattr(NotebookClient, "start_new_kernel_client", run_sync(start))
    return starts


def notebook() -> nbformat.NotebookNode:
    return nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("answer = 6 * 7")])


def test_a_kernel_that_dies_while_starting_is_started_again(monkeypatch, tmp_path):
    starts = kernels_dying_at_start(monkeypatch, deaths=1)
    result, _ = run_submission(notebook(), tmp_path, lambda: [], ExecutionConfig())
    assert len(starts) == 2
    assert result.status == "ok", result.message


def test_a_kernel_that_never_starts_is_given_up_on(monkeypatch, tmp_path):
    starts = kernels_dying_at_start(monkeypatch, deaths=KERNEL_START_ATTEMPTS)
    with pytest.raises(RuntimeError, match="died"):  # the pipeline reports it as kernel_died
        run_submission(notebook(), tmp_path, lambda: [], ExecutionConfig())
    assert len(starts) == KERNEL_START_ATTEMPTS


def test_a_kernel_ready_at_its_first_answer_attributes_every_output_to_its_cell(tmp_path):
    # The client does not wait for IOPub to go quiet after kernel_info (manager.PromptKernelClient):
    # the first cells' errors still land on the right cells, and only there.
    nb = nbformat.v4.new_notebook(
        cells=[nbformat.v4.new_code_cell(s) for s in ("print('first')", "1 / 0", "x = 1")]
    )
    result, _ = run_submission(nb, tmp_path, lambda: [], ExecutionConfig())
    assert result.status == "cell_errors"
    assert [(e.cell, e.kind) for e in result.errors] == [(2, "ZeroDivisionError")]


def test_a_kernel_that_ignores_its_interrupt_is_interrupted_once_and_restarted(
    monkeypatch, tmp_path, never_answers
):
    # nbclient interrupts a cell that runs over, then waits for its output; the grader then gives
    # the kernel what is left of RESPONSE_TIMEOUT to answer, and does not interrupt it again (a
    # second interrupt came with a second wait, 8 s more of a hung kernel's every grading).
    interrupts: list[int] = []
    original = SandboxedKernelManager.interrupt_kernel

    def counted(self, *args, **kwargs):
        interrupts.append(1)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(SandboxedKernelManager, "interrupt_kernel", counted)
    # (it sleeps rather than spins: the same silence, without ten seconds of a core)
    ignores = "import signal, time\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\ntime.sleep(3600)"
    nb = nbformat.v4.new_notebook(
        cells=[nbformat.v4.new_code_cell(s) for s in (ignores, "answer = 6 * 7")]
    )
    result, _ = run_submission(nb, tmp_path, lambda: [], ExecutionConfig(cell_timeout=2))
    assert interrupts == [1]
    assert result.status == "kernel_died"
    assert [(c.cell, c.why) for c in result.skipped_cells] == [(1, HUNG)]


def test_a_grading_s_kernel_announces_only_what_the_grader_reads(monkeypatch, tmp_path):
    # After its warm-up (kernel_side.warm_up) the kernel publishes no execute_input and no "busy":
    # nbclient needs neither; every cell's outputs, errors and "idle" still arrive.
    seen: list[tuple[int, str, str]] = []  # (cell index, message type, state)
    original = NotebookClient.process_message

    def recorded(self, msg, cell, cell_index):
        state = msg["content"].get("execution_state", "")
        seen.append((cell_index, msg["header"]["msg_type"], state))
        return original(self, msg, cell, cell_index)

    monkeypatch.setattr(NotebookClient, "process_message", recorded)
    nb = nbformat.v4.new_notebook(
        cells=[nbformat.v4.new_code_cell(s) for s in ('print("hi")', "6 * 7", "1 / 0")]
    )
    result, _ = run_submission(nb, tmp_path, lambda: [], ExecutionConfig())
    assert [(e.cell, e.kind) for e in result.errors] == [(3, "ZeroDivisionError")]
    of_cells = [(i, kind, state) for i, kind, state in seen if i < 3]
    assert of_cells == [
        (0, "stream", ""),
        (0, "status", "idle"),
        (1, "execute_result", ""),
        (1, "status", "idle"),
        (2, "error", ""),
        (2, "status", "idle"),
    ]


def test_the_grader_s_own_cell_is_the_cell_nbformat_makes():
    made = kernel_module._grader_cell("print(1)")
    expected = nbformat.v4.new_code_cell("print(1)")
    assert made.keys() == expected.keys() and made.id != expected.id
    assert {**made, "id": ""} == {**expected, "id": ""}
    nbformat.validate(nbformat.v4.new_notebook(cells=[made]))
