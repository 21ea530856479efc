"""The ways grading results render themselves for people: the terminal score table, the Markdown
feedback and the words for a missing written answer (`render`), the feedback page (`html`, with
`safe_markdown` for the students' and the lab's Markdown in it), the class overview
(`overview`) and the similarity page (`similarity_page`). Gradescope's results.json is
`grader.gradescope.results`. The results themselves are values of the model
(`grader.model.results`)."""
