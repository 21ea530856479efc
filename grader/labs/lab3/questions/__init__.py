"""Lab 3's automatically graded questions: one module each, declaring its `QUESTION` (tests,
points, visibility, judges, inputs) and the public judges; the hidden ones are in `../hidden`."""
