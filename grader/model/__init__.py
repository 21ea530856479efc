"""The data model every layer shares, at the bottom: what a lab declares (`lab`), what the grader
asks of the kernel and gets back (`runs`), and the grading's results (`results`). It imports nothing
else of the grader; everything above imports it."""
