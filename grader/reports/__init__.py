"""The ways grading results render themselves for people: the score table and Markdown feedback
(`render`), the feedback page (`html`), a CSV-safe and Markdown-safe text (`markdown`). The results
themselves are values of the model (`grader.model.results`)."""
