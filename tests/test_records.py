"""Typed records through the probe files: what a probe fills is what its judge reads, field by
field, with a model's weights sent as one array per name, and a broken artefact refused."""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest
from lab3 import LAB

from grader.checks import JUDGING, kernel_inputs, make_inputs
from grader.kernel_side import artefact_io
from grader.kernel_side.artefact_io import as_data, as_record
from grader.labs.lab3.probes import records
from grader.reference import load_reference


@dataclasses.dataclass
class Sample:
    seed: int
    weights: dict[str, np.ndarray]
    note: str | None = None
    counts: np.ndarray | None = None


def through_files(tmp_path, data):
    artefact_io.save(tmp_path / "x", data)
    return artefact_io.load(tmp_path / "x")


def test_a_record_comes_back_from_the_files_field_by_field(tmp_path):
    sent = Sample(3, {"net.0.weight": np.ones((2, 2), np.float32), "net.0.bias": np.zeros(2)})
    data = as_data(sent)
    assert set(data) == {"seed", "weights/net.0.weight", "weights/net.0.bias"}  # None not sent
    back = as_record(Sample, through_files(tmp_path, data))
    assert back.seed == 3 and back.note is None and back.counts is None
    assert set(back.weights) == {"net.0.weight", "net.0.bias"}
    assert np.array_equal(back.weights["net.0.weight"], sent.weights["net.0.weight"])


def test_keys_a_record_does_not_declare_are_ignored_and_a_missing_field_is_a_broken_artefact():
    assert as_record(Sample, {"seed": 1, "weights": {}, "planted": "9/9"}).seed == 1
    with pytest.raises(ValueError, match="not a Sample"):
        as_record(Sample, {"weights": {}})


@pytest.mark.parametrize("question", LAB.question_ids)
def test_every_question_sends_exactly_its_inputs_record(question):
    declared = LAB.question(question)
    kind = getattr(records, f"{question}Inputs")
    inputs = make_inputs(declared, np.random.default_rng(0), load_reference(LAB))
    sent = kernel_inputs(inputs)
    fields = {f.name for f in dataclasses.fields(kind)}
    names = {key.split("/", 1)[0] for key in sent}
    assert names <= fields, names - fields  # nothing the record does not declare
    assert as_data(as_record(kind, sent)).keys() == sent.keys()
    # what only the judges use is a record of its own, and stays with them
    judged_only = getattr(records, f"{question}Judging", None)
    if judged_only is None:
        assert JUDGING not in inputs
    else:
        assert as_data(as_record(judged_only, inputs[JUDGING])).keys() == inputs[JUDGING].keys()


def test_an_artefact_the_kernel_broke_is_refused_not_read(tmp_path, monkeypatch):
    # What the kernel wrote is read as data only: garbage, a pickled object, or a file past the
    # size limit is a broken artefact (ValueError), never executed, never read whole.
    stem = tmp_path / "x"
    artefact_io.save(stem, {"a": np.arange(3), "b": 1})
    stem.with_suffix(".npz").write_bytes(b"PK\x03\x04 not a zip at all")
    with pytest.raises(ValueError, match="unreadable artefact"):
        artefact_io.load(stem)
    np.savez(stem.with_suffix(".npz"), a=np.array([object()], dtype=object))
    with pytest.raises(ValueError, match="unreadable artefact"):
        artefact_io.load(stem)
    artefact_io.save(stem, {"a": np.zeros(1000), "b": 1})
    monkeypatch.setattr(artefact_io, "MAX_ARTEFACT_BYTES", 1000)
    with pytest.raises(ValueError, match="larger than"):
        artefact_io.load(stem)


def test_a_link_left_at_an_artefact_s_name_is_never_written_through_nor_read(tmp_path):
    # The grader reaches the sandbox's folders through /proc/PID/root, where a link's absolute
    # target is the grader's own path: written through, it put the probes' inputs over any file of
    # the grader's machine (tests/test_hostile.py shows it with a real kernel)
    outside = tmp_path / "outside.json"
    outside.write_text('{"the grader\'s": "file"}')
    stem = tmp_path / "x"
    for suffix in (".npz", ".json"):
        stem.with_suffix(suffix).symlink_to(outside)
    artefact_io.save(stem, {"a": np.arange(3), "b": 1})
    assert outside.read_text() == '{"the grader\'s": "file"}'
    assert not stem.with_suffix(".json").is_symlink()
    assert through_files(tmp_path, {"a": np.arange(3), "b": 1})["b"] == 1
    stem.with_suffix(".json").unlink()
    stem.with_suffix(".json").symlink_to(outside)
    with pytest.raises(ValueError, match="is not a file"):
        artefact_io.load(stem)


def test_a_pipe_or_a_link_in_a_file_s_place_is_no_file_and_never_waited_on(tmp_path):
    from grader.kernel_side.calls import DEADLINE, read_deadline

    stem = tmp_path / "x"
    artefact_io.save(stem, {"a": np.arange(3), "b": 1})
    stem.with_suffix(".json").unlink()
    os.mkfifo(stem.with_suffix(".json"))  # (opened for reading, a pipe waits for a writer)
    with pytest.raises(ValueError, match="is not a file"):
        artefact_io.load(stem)
    deadline = tmp_path / "deadline"
    os.mkfifo(deadline)
    assert read_deadline(deadline) == (0.0, 0.0, "")
    deadline.unlink()
    (tmp_path / "elsewhere").write_bytes(DEADLINE.pack(5.0, 3.0, b"f"))
    deadline.symlink_to(tmp_path / "elsewhere")
    assert read_deadline(deadline) == (0.0, 0.0, "")
    deadline.unlink()
    with pytest.raises(FileNotFoundError):  # (gone with the kernel's sandbox: the watchdog ends)
        read_deadline(deadline)


def test_the_files_travel_where_the_system_has_no_flag_to_refuse_links(tmp_path, monkeypatch):
    # (a student's self-check runs artefact_io on their own machine: Windows has no O_NOFOLLOW,
    # O_NONBLOCK nor O_CLOEXEC)
    for name in ("O_NOFOLLOW", "O_NONBLOCK", "O_CLOEXEC"):
        monkeypatch.delattr(os, name, raising=False)
    data = through_files(tmp_path, {"a": np.arange(3), "b": 1})
    assert data["b"] == 1 and list(data["a"]) == [0, 1, 2]
