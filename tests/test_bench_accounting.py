"""The benchmark's CPU accounting (benchmarks/whole_process.py, issue 31): a batch's kernels are
its zygote's children, reaped by it, and all they spent counts as the kernels', however short
their lives; the grader's own is the rest."""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import whole_process  # noqa: E402

# A stand-in zygote (its command line names zygote_server.py, as the grader's does): a subreaper
# that forks short-lived "kernels", each burning BURN seconds of CPU, far less than a sample's
# interval, then reaps them.
ZYGOTE = """
import ctypes, os, time
ctypes.CDLL(None).prctl(36, 1, 0, 0, 0)  # PR_SET_CHILD_SUBREAPER
for _ in range({children}):
    pid = os.fork()
    if pid == 0:
        start = time.thread_time()
        while time.thread_time() - start < {burn}:
            pass
        os._exit(0)
    os.waitpid(pid, 0)
time.sleep(0.2)  # (sampled once more with all of them reaped)
"""


@pytest.mark.kernel  # (it starts a process)
@pytest.mark.skipif(not whole_process.Cgroup.available(), reason="needs a writable cgroup")
def test_kernels_too_short_lived_to_be_sampled_count_as_the_kernels_cpu(tmp_path):
    children, burn = 20, 0.01
    script = tmp_path / "zygote_server.py"
    script.write_text(textwrap.dedent(ZYGOTE.format(children=children, burn=burn)))
    measured = whole_process.run_measured([sys.executable, str(script)], tmp_path)
    # every child's CPU is the kernels' (the sampler saw almost none of them alive), and nearly
    # all the cgroup's CPU is theirs or the zygote's
    assert measured["kernel"] >= children * burn * 0.9, measured
    assert measured["kernel"] <= measured["cpu"] + 0.011, measured  # (whole clock ticks)
    assert measured["kinds"][whole_process.KERNELS] == pytest.approx(measured["kernel"])
