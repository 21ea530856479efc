"""Kernel-side halves of the checks: each `probe(namespace, inputs) -> outputs` calls the student's
functions on the grader's inputs and returns raw results (arrays, numbers, error descriptions)."""
