"""Talking to the kernel: run a submission headlessly in a sandbox, then the grader's probes.

This package knows nothing of grading: it returns plain artefacts (what ran, what failed, what the
probes wrote), and the checks judge them in the grader's own process. Its modules: `kernel` (runs a
notebook with nbclient, starting a fresh kernel when one dies), `runs` (the plain values it
returns), `notebook` (reading a submission), `sandbox` (the isolation a kernel gets: bubblewrap,
another user, limits). What runs inside the kernel is the separate package `grader.kernel_side`,
which imports nothing of this one. Nothing is imported here, so that the self-check loads without
nbclient.
"""
