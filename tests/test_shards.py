"""A class split across machines: which part a submission falls in, the shard a task is handed by
its scheduler, and the merge of the parts (no kernel: the reports here are made up, as a
finished shard leaves them)."""

from __future__ import annotations

import csv
import json
import random
import shutil
from pathlib import Path

import pytest

from grader.batch import Submission, discover, output_stem
from grader.batch.shards import (
    SHARD_FILE,
    Shard,
    ShardError,
    merge_shards,
    parse_shard,
    part_of,
    shard_of,
    write_record,
)
from grader.cli import batch as batch_cli
from grader.cli import main

# ---- the split ---------------------------------------------------------------------------------


def class_paths(n: int, seed: int = 0) -> list[str]:
    rng = random.Random(seed)
    return [f"student{rng.randrange(10**9)}/lab3.ipynb" for _ in range(n)]


def test_a_late_submission_moves_no_other():
    paths = class_paths(500)
    before = {p: part_of(p, 7) for p in paths}
    after = {p: part_of(p, 7) for p in [*paths, "late/lab3.ipynb"]}
    assert {p: after[p] for p in paths} == before


def test_the_parts_are_disjoint_cover_the_class_and_are_balanced():
    paths = class_paths(10_000)
    owner = {p: part_of(p, 50) for p in paths}
    parts = [[p for p in paths if owner[p] == k] for k in range(50)]
    assert sorted(p for part in parts for p in part) == sorted(paths)
    sizes = [len(part) for part in parts]
    # 200 each on average: a hash's parts differ by a few standard deviations (sqrt(200) = 14)
    assert max(sizes) - min(sizes) < 100 and all(abs(s - 200) < 50 for s in sizes)


def test_the_part_depends_on_the_path_only():
    assert part_of("ann/lab3.ipynb", 3) == part_of("ann/lab3.ipynb", 3)
    assert len({part_of(f"s{i}/lab3.ipynb", 3) for i in range(30)}) == 3


# ---- the shard a task grades --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("given", "expected"),
    [("0/3", (0, 3)), ("2/3", (2, 3)), (" 1 / 4 ", (1, 4)), ("/5", (None, 5))],
)
def test_a_shard_is_k_of_n(given, expected):
    assert parse_shard(given) == expected


@pytest.mark.parametrize(
    ("given", "says"),
    [
        ("3/3", "must be below N"),
        ("1", "expected K/N"),
        ("a/b", "expected K/N"),
        ("0/0", "at least 1"),
    ],
)
def test_a_shard_that_cannot_be_is_a_clear_error(given, says):
    with pytest.raises(ShardError, match=says):
        parse_shard(given)


def test_no_shard_and_no_scheduler_is_the_whole_class():
    assert shard_of(None, {}) is None


def test_a_slurm_array_task_gives_its_shard():
    environ = {"SLURM_ARRAY_TASK_ID": "2", "SLURM_ARRAY_TASK_COUNT": "3"}
    assert shard_of(None, environ) == Shard(2, 3)
    assert shard_of("/3", environ) == Shard(2, 3)
    assert shard_of("2/3", environ) == Shard(2, 3)


def test_a_slurm_array_that_starts_at_1_counts_from_its_first_task():
    environ = {
        "SLURM_ARRAY_TASK_ID": "1",
        "SLURM_ARRAY_TASK_MIN": "1",
        "SLURM_ARRAY_TASK_COUNT": "3",
    }
    assert shard_of(None, environ) == Shard(0, 3)


def test_a_kubernetes_index_needs_the_count_from_the_flag():
    assert shard_of("/4", {"JOB_COMPLETION_INDEX": "3"}) == Shard(3, 4)
    with pytest.raises(ShardError, match="pass --shard /N"):
        shard_of(None, {"JOB_COMPLETION_INDEX": "3"})
    with pytest.raises(ShardError, match="part 4 of 4 does not exist"):
        shard_of("/4", {"JOB_COMPLETION_INDEX": "4"})


@pytest.mark.parametrize(
    ("given", "environ", "names"),
    [
        (
            "1/3",
            {"SLURM_ARRAY_TASK_ID": "2", "SLURM_ARRAY_TASK_COUNT": "3"},
            "SLURM_ARRAY_TASK_ID=2",
        ),
        ("2/4", {"SLURM_ARRAY_TASK_ID": "2", "SLURM_ARRAY_TASK_COUNT": "3"}, "COUNT=3"),
        ("0/4", {"JOB_COMPLETION_INDEX": "1"}, "JOB_COMPLETION_INDEX=1"),
    ],
)
def test_a_flag_and_a_scheduler_that_disagree_name_both(given, environ, names):
    with pytest.raises(ShardError) as raised:
        shard_of(given, environ)
    assert f"--shard {given}" in str(raised.value) and names in str(raised.value)


def test_batch_grades_only_its_part_into_its_own_folder(tmp_path, monkeypatch):
    folder = tmp_path / "class"
    for i in range(12):
        (folder / f"s{i}").mkdir(parents=True)
        (folder / f"s{i}" / "lab3.ipynb").write_text("{}")
    seen = []

    def fake_run(submissions, config):
        seen.append((submissions, config.out))
        return _Summary()

    monkeypatch.setattr(batch_cli, "run_batch", fake_run)
    monkeypatch.setenv("SLURM_ARRAY_TASK_ID", "1")
    monkeypatch.setenv("SLURM_ARRAY_TASK_COUNT", "3")
    out = tmp_path / "graded"
    assert main(["batch", str(folder), "--out", str(out), "--isolation", "none"]) == 0
    ((submissions, shard_out),) = seen
    everyone = discover(str(folder))
    assert shard_out == out / "shard-1-of-3"
    assert [s.relative for s in submissions] == [
        s.relative for s in everyone if part_of(s.relative, 3) == 1
    ]
    record = json.loads((shard_out / SHARD_FILE).read_text())
    assert record["finished"] and [o["file"] for o in record["owned"]] == [
        s.relative for s in submissions
    ]


def test_a_shard_the_scheduler_contradicts_is_a_usage_error(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("SLURM_ARRAY_TASK_ID", "0")
    monkeypatch.setenv("SLURM_ARRAY_TASK_COUNT", "2")
    (tmp_path / "a.ipynb").write_text("{}")
    assert main(["batch", str(tmp_path), "--out", str(tmp_path / "o"), "--shard", "1/2"]) == 2
    assert (
        "--shard 1/2 disagrees with the scheduler's SLURM_ARRAY_TASK_ID=0"
        in capsys.readouterr().err
    )


class _Summary:
    interrupted = False
    missing: list[str] = []
    notes: list[str] = []

    def count(self, outcome: str) -> int:
        return 0


# ---- the merge ---------------------------------------------------------------------------------


def report(score: float) -> dict:
    """A report as a grading writes it, with its score on Q2 (full marks elsewhere)."""
    q = {
        "id": "Q2",
        "score": score,
        "max_score": 2.0,
        "tests": [
            {
                "name": "sensible",
                "score": score,
                "max_score": 2.0,
                "status": "passed" if score == 2 else "failed",
                "feedback": "",
                "hidden": False,
            }
        ],
    }
    others = [
        {"id": qid, "score": q_max, "max_score": q_max, "tests": []}
        for qid, q_max in (("Q4", 2.0), ("Q5", 4.0), ("Q6", 2.0))
    ]
    return {
        "submission": "lab3.ipynb",
        "score": score + 8,
        "max_score": 10.0,
        "questions": [q, *others],
        "execution": {"status": "ok", "seconds": 1.0, "errors": [], "isolation": "bwrap"},
        "answers": [],
        "grader_version": "test",
        "environment": {},
    }


def finished_shards(out: Path, scores: dict[str, float], count: int) -> dict[str, Shard]:
    """Shard folders as `batch --shard` leaves them, one report per submission, by its part."""
    owners = {}
    for k in range(count):
        shard = Shard(k, count)
        folder = shard.folder(out)
        folder.mkdir(parents=True)
        owned = []
        for relative, score in scores.items():
            if part_of(relative, count) != k:
                continue
            sub = Submission(Path("/nowhere") / relative, relative, output_stem(relative))
            owned.append(sub)
            (folder / f"{sub.stem}.json").write_text(json.dumps(report(score)))
            (folder / f"{sub.stem}.md").write_text("feedback")
            (folder / f"{sub.stem}.meta.json").write_text(json.dumps({"source": relative}))
            owners[relative] = shard
        write_record(shard, out, owned, finished=True)
    return owners


SCORES = {f"s{i}/lab3.ipynb": float(i % 3) for i in range(10)}


def gradebook_rows(out: Path) -> dict[str, dict[str, str]]:
    with (out / "gradebook.csv").open(newline="") as source:
        return {row["file"]: row for row in csv.DictReader(source)}


def test_the_merge_writes_one_batch_s_outputs(tmp_path):
    out = tmp_path / "graded"
    finished_shards(out, SCORES, 3)
    assert main(["merge", str(out)]) == 0
    rows = gradebook_rows(out)
    assert {f: float(r["Q2"]) for f, r in rows.items()} == SCORES
    assert (out / "manual-scores.csv").is_file() and (out / "answers" / "index.html").is_file()
    assert len(list(out.glob("*.meta.json"))) == len(SCORES)
    overview = (out / "index.html").read_text(encoding="utf-8")  # over the whole class
    assert f"{len(SCORES)} submissions graded" in overview


def test_merge_status_counts_each_shard_s_progress(tmp_path, capsys):
    out = tmp_path / "graded"
    owners = finished_shards(out, SCORES, 2)
    write_record(Shard(1, 2), out, [], finished=False)  # a shard still running, nothing owned yet
    assert main(["merge", str(out), "--status"]) == 0
    text = capsys.readouterr().out
    owned0 = sum(shard.index == 0 for shard in owners.values())
    assert f"shard-0-of-2: {owned0} of {owned0} graded, finished" in text
    assert "shard-1-of-2: 0 of 0 graded, running or stopped" in text


@pytest.mark.parametrize("problem", ["missing", "unfinished", "conflict", "mixed counts"])
def test_a_merge_that_cannot_be_made_changes_nothing_and_says_why(tmp_path, capsys, problem):
    out = tmp_path / "graded"
    owners = finished_shards(out, SCORES, 3)
    if problem == "missing":
        shutil.rmtree(out / "shard-2-of-3")
        says = "shard-2-of-3 is missing"
    elif problem == "unfinished":
        record = json.loads((out / "shard-1-of-3" / SHARD_FILE).read_text())
        record["finished"] = False
        (out / "shard-1-of-3" / SHARD_FILE).write_text(json.dumps(record))
        says = "shard-1-of-3 has not finished ("
    elif problem == "conflict":
        relative = "s4/lab3.ipynb"
        mine = owners[relative]
        other = Shard((mine.index + 1) % 3, 3)
        sub = Submission(Path("/x"), relative, output_stem(relative))
        (other.folder(out) / f"{sub.stem}.json").write_text(json.dumps(report(0.5)))
        record = json.loads((other.folder(out) / SHARD_FILE).read_text())
        record["owned"].append({"file": relative, "stem": sub.stem})
        (other.folder(out) / SHARD_FILE).write_text(json.dumps(record))
        first, second = sorted([mine, other], key=lambda s: s.index)
        says = f"{relative} was graded by {first.name} and {second.name} with different results"
    else:
        (out / "shard-0-of-4").mkdir()
        write_record(Shard(0, 4), out, [], finished=True)
        says = "shards of 3 and 4 parts"
    before = sorted(p.name for p in out.iterdir())
    assert main(["merge", str(out)]) == 1
    assert says in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == before  # nothing was written in OUT


def test_a_merge_error_is_shard_error():
    with pytest.raises(ShardError, match="no shard-K-of-N folders"):
        merge_shards(Path("/"))


# ---- a shard of a Gradescope export ----------------------------------------------------------


def test_a_shard_names_only_the_export_s_folders_that_have_no_notebook(tmp_path, monkeypatch):
    """Each shard grades a part of the export: the others' folders are not 'with no notebook'."""
    from answer_fakes import fake_command
    from test_gradescope_export import METADATA_TEXT, export

    from grader.batch import BatchConfig, BatchSummary, run_batch
    from grader.batch.shards import Shard
    from grader.batch.stamp import CourseContext
    from grader.course.gradescope_export import METADATA, prepare_input

    root = export(tmp_path / "export")
    empty = "submission_2000:\n  :submitters:\n  - :name: Nobody\n"
    (root / METADATA).write_text(METADATA_TEXT + empty, encoding="utf-8")
    # The command line hands the batch the whole class, found before the shard's part is taken
    seen = []
    monkeypatch.setattr(
        batch_cli, "run_batch", lambda subs, config: seen.append((subs, config)) or BatchSummary()
    )
    argv = [str(root), "--out", str(tmp_path / "cli"), "--shard", "0/2", "--isolation", "none"]
    assert batch_cli.main(argv) == 0
    ((owned, config),) = seen
    everyone = [s.relative for s in discover(str(root))]
    assert config.course.whole_class == tuple(everyone)
    assert len(owned) < len(everyone)  # a part of the class (the split of these three)
    # Graded shard by shard, each names the one folder with no notebook, and only it
    prepared = prepare_input(str(root), tmp_path / "out")
    context = CourseContext(export=prepared.export, whole_class=tuple(everyone))
    subs = discover(prepared.target)
    for k in range(2):
        shard = Shard(k, 2)
        owned = [s for s in subs if shard.owns(s)]
        out = shard.folder(tmp_path / "out")
        config = BatchConfig(out=out, command=fake_command, progress=False, course=context)
        summary = run_batch(owned, config)
        notes = [n for n in summary.notes if "export folders with no notebook" in n]
        assert notes == ["export folders with no notebook (nothing graded): submission_2000"]
    # without the whole class, a shard would name the other shard's folders too (the bug)
    alone = CourseContext(export=prepared.export)
    config = BatchConfig(out=tmp_path / "alone", command=fake_command, progress=False, course=alone)
    summary = run_batch(subs[:1], config)
    (note,) = [n for n in summary.notes if "export folders with no notebook" in n]
    assert "submission_2000" in note and subs[1].relative.split("/")[0] in note
