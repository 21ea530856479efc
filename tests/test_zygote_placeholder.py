"""The placeholder a zygote's kernel is forked beside (execution/zygote.py): bubblewrap's sandbox
lives as long as it does, so it must end when the kernel ends, and at once when no kernel comes.
Run here outside a sandbox, with a stand-in for the kernel."""

from __future__ import annotations

import os
import subprocess
import time

from grader.execution.zygote import kernel_in_sandbox, placeholder_command


def placeholder() -> subprocess.Popen[bytes]:
    return subprocess.Popen(placeholder_command(), stdin=subprocess.PIPE)


def test_the_placeholder_ends_when_the_kernel_it_is_told_of_ends():
    kernel = subprocess.Popen(["sleep", "0.6"])
    waiting = placeholder()
    assert waiting.stdin is not None
    waiting.stdin.write(f"{kernel.pid}\n".encode())
    waiting.stdin.close()
    time.sleep(0.3)
    assert waiting.poll() is None  # the kernel still runs
    kernel.wait()
    assert waiting.wait(timeout=5) == 0


def test_the_placeholder_ends_at_once_when_no_kernel_is_told():
    waiting = placeholder()
    assert waiting.stdin is not None
    started = time.monotonic()
    waiting.stdin.close()  # the grader could not start one (or died)
    waiting.wait(timeout=5)
    assert time.monotonic() - started < 1


def test_a_process_s_pid_in_its_own_namespace_is_read_from_the_kernel():
    assert kernel_in_sandbox(os.getpid()) == os.getpid()  # (one namespace here)
    ended = subprocess.Popen(["true"])
    ended.wait()
    assert kernel_in_sandbox(ended.pid) is None
