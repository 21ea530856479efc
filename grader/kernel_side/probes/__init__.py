"""The lab's probes: one module per question, calling the student's functions in the kernel.

This package is empty in the grader's source: the lab's `probes` folder is its content. In the
kernel, the sandbox copies that folder here; in the grader's own process (the self-check, tests)
`grader.kernel_side.mount_probes` points this package at it. Either way a probe imports the
kernel-side helpers relatively (`from ..calls import call`) and its lab's own modules as siblings.
"""
