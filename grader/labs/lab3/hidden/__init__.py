"""The hidden tests: run by the grader, never shipped to students (the student kit leaves this
package out, and the self-check never imports it). Students see only whether they passed.

Each module, named after its question, has `make_inputs(rng, reference, public_inputs)` (the extra
inputs its tests need, drawn after the public ones) and `judges(inputs)` (its graded functions' names
-> their hidden judges), as a question's module has.
"""
