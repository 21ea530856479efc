"""The labs this grader ships: each a package with a `LAB` (see `grader.model.lab`). The engine
imports none of them by name; `load_lab` picks one (Lab 3 unless told otherwise)."""
