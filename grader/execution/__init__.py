"""Talking to the kernel: run a submission headlessly, then run the grader's probes in the same kernel.

This package knows nothing of grading: it returns plain artefacts (what ran, what failed, what the
probes wrote), and the checks judge them in the grader's own process. Its modules: `kernel` (runs a
notebook with nbclient), `runs` (the plain values it returns), `notebook` (reading a submission),
`sandbox` (limits and clean-up), `artefact_io` (the files that cross the boundary), `kernel_side` and
`probes/` (what runs inside the student's kernel). Nothing is imported here, so that the kernel side
loads without nbclient.
"""
