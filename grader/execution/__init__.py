"""Talking to the kernel: run a submission headlessly in a sandbox, then the grader's probes.

This package knows nothing of grading: it returns plain artefacts (what ran, what failed, what the
probes wrote), and the checks judge them in the grader's own process. Its modules: `run` (runs a
notebook, then the probes, starting a fresh kernel when one dies), `kernel` (one kernel, with
nbclient), `manager` (jupyter_client's side of a sandboxed kernel), `scratch` (a grading's
folder), `watchdog` (stops a call that outlives its timeout), `messages` (what happened, in
words), `notebook` (reading a submission), `isolation` (the isolation a kernel gets: bubblewrap,
another user, none; its user and environment), `bwrap` (bubblewrap's command line), `resources`
(the limits), `zygote` (kernels forked from a preloaded parent). What runs inside the kernel is
the separate package `grader.kernel_side`, which imports nothing of this one. Nothing is imported
here, so that the self-check loads without nbclient.
"""
