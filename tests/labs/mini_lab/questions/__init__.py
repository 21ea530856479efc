"""The mini lab's questions: Q1 standardise(x), Q2 moving_average(x, k) (which calls standardise
in the student's code: the grader lends the reference's)."""
