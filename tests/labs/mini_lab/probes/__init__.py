"""The mini lab's probes, imported as `grader.kernel_side.probes.<module>` only."""
