"""What a course adds around the grades: its late policy (`course.toml`: `policy`), Gradescope's
"Export Submissions" folder or zip as the batch's input (`gradescope_export`), the gradebook's
columns, theirs and those for students and lateness (`columns`), and the LMS's grade import files (`lms`: Canvas,
Moodle); the batch stamps them on each report (`grader.batch.stamp`). Pure functions with typed results; bad input raises `CourseError`, whose
message names the file and the key or row."""

from grader.course.policy import CourseError, CoursePolicy, late_verdict, load_course

__all__ = ["CourseError", "CoursePolicy", "late_verdict", "load_course"]
