"""Lab 3's kernel-side probes, one module per question, and the model the Q5/Q6 probes train.

The probe modules are imported only as `grader.kernel_side.probes.<module>` (the sandbox copies
this folder there in the kernel; `kernel_side.mount_probes` points it here in the grader), since
they import the kernel-side helpers relatively. `models` imports nothing of the grader, so the
checks import it from here too.
"""
