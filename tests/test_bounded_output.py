"""What the grader keeps of a kernel's output is bounded as it arrives (grader/execution/bounded.py):
the messages' contents past a size are never parsed, and the outputs past a cell's and a grading's
caps are counted and dropped. No kernel: messages made with jupyter_client's own session."""

from __future__ import annotations

import json

import nbformat
import pytest
import zmq
from jupyter_client.session import Session
from nbformat.v4 import output_from_msg

from grader.execution import bounded
from grader.execution.bounded import DROPPED, BoundedSession, OutputBound


def _wire(msg_type: str, content: dict) -> list[bytes]:
    """A message as it travels: jupyter_client's serialisation, signed with the key both share."""
    sender = Session(key=b"secret")
    message = sender.msg(msg_type, content)
    return sender.serialize(message)[1:]  # the delimiter is what feed_identities strips


def test_a_small_message_is_read_as_jupyter_client_reads_it():
    parts = _wire("stream", {"name": "stdout", "text": "hello"})
    message = BoundedSession(key=b"secret").deserialize(parts)
    assert message["content"] == {"name": "stdout", "text": "hello"}


def test_an_oversized_stream_is_summarised_unread_and_counted():
    text = "x" * (bounded.MAX_CONTENT_BYTES + 10)
    parts = _wire("stream", {"name": "stderr", "text": text})
    message = BoundedSession(key=b"secret").deserialize(parts)
    assert message["content"]["text"] == ""
    assert message["content"]["name"] == "stderr"
    assert message["content"][DROPPED] > bounded.MAX_CONTENT_BYTES


def test_an_oversized_error_keeps_its_name_and_drops_its_text():
    huge = "z" * (bounded.MAX_CONTENT_BYTES + 10)
    content = {"traceback": [huge], "ename": "ValueError", "evalue": huge, "status": "error"}
    message = BoundedSession(key=b"secret").deserialize(_wire("execute_reply", content))
    assert message["content"]["ename"] == "ValueError"
    assert message["content"]["status"] == "error"
    assert "z" not in message["content"]["evalue"] and message["content"]["traceback"] == []


def test_zero_copy_frames_are_summarised_too():
    text = "x" * (bounded.MAX_CONTENT_BYTES + 10)
    frames = [zmq.Frame(p) for p in _wire("display_data", {"data": {"text/plain": text}})]
    message = BoundedSession(key=b"secret").deserialize(frames, copy=False)
    assert message["content"]["data"] == {}


def test_a_forged_oversized_message_is_still_refused():
    parts = _wire("stream", {"name": "stdout", "text": "x" * (bounded.MAX_CONTENT_BYTES + 10)})
    try:
        BoundedSession(key=b"another key").deserialize(parts)
    except ValueError as error:
        assert "Signature" in str(error)
    else:
        raise AssertionError("an unsigned message was read")


def test_outputs_past_a_cells_cap_are_dropped_and_counted():
    bound = OutputBound(per_cell=100, per_grading=1000)
    line = {"output_type": "stream", "name": "stdout", "text": "y" * 60}
    assert bound.admit(dict(line), 0, 3)
    assert not bound.admit(dict(line), 0, 3)  # 120 > 100
    assert bound.dropped == {3: 60}
    bound.forget(3)  # the next cell (or the same one run again) has its own room
    assert bound.admit(dict(line), 0, 4)


def test_outputs_past_a_gradings_cap_are_dropped_whatever_the_cell():
    bound = OutputBound(per_cell=100, per_grading=150)
    line = {"output_type": "stream", "name": "stdout", "text": "y" * 60}
    assert bound.admit(dict(line), 0, 1) and bound.admit(dict(line), 0, 2)
    assert not bound.admit(dict(line), 0, 3)
    assert bound.dropped == {3: 60}


def test_an_error_is_always_kept_but_cut_short():
    bound = OutputBound(per_cell=10, per_grading=10)
    error = {
        "output_type": "error",
        "ename": "ValueError",
        "evalue": "z" * 10**6,
        "traceback": ["frame"] * 1000 + ["Cell In[3], line 2, in simple_policy\n" + "z" * 10**6],
    }
    assert bound.admit(error, 0, 1)
    assert len(error["evalue"]) == bounded.ERROR_TEXT_CHARS
    assert len(error["traceback"]) == bounded.ERROR_ENTRIES
    assert error["traceback"][-1].startswith("Cell In[3], line 2, in simple_policy")


# What nbformat's output_from_msg makes of each kind of output message (a display's `transient`
# is the message's, not the output's)
VALID = [
    ("stream", {"name": "stderr", "text": "hello\n"}),
    ("display_data", {"data": {"text/plain": "x", "image/png": "iVBOR"}, "metadata": {}}),
    (
        "display_data",
        {"data": {"application/json": {"a": [1]}}, "metadata": {"a": 1}, "transient": {}},
    ),
    ("execute_result", {"data": {"text/plain": "3"}, "metadata": {}, "execution_count": 7}),
    ("error", {"ename": "ValueError", "evalue": "no", "traceback": ["a", "b"]}),
]


@pytest.mark.parametrize(("kind", "content"), VALID)
def test_an_output_is_made_as_nbformat_makes_it(kind, content):
    made = bounded.output_node(kind, content)
    expected = output_from_msg({"header": {"msg_type": kind}, "content": content})
    assert json.dumps(made) == json.dumps(expected)  # the same fields, in the same order
    assert isinstance(made, nbformat.NotebookNode) and made.output_type == kind


MALFORMED = [
    ("display_data", {"data": {"text/plain": 5}, "metadata": {}}),  # display(raw=True) of a number
    ("display_data", {"data": [1, 2], "metadata": 7}),
    ("execute_result", {"data": {"text/plain": "3"}, "metadata": {}}),  # no execution_count
    ("stream", {"name": "stdout", "text": {"a": 1}}),
    ("stream", {"text": "no name"}),
    ("error", {"ename": "E", "evalue": "v", "traceback": "not a list"}),
    ("stream", "not an object"),
]


@pytest.mark.parametrize(("kind", "content"), MALFORMED)
def test_a_message_that_is_no_valid_output_makes_none(kind, content):
    assert bounded.output_node(kind, content) is None
    # what nbformat makes of it: an error, which ended the grading
    with pytest.raises((KeyError, TypeError, nbformat.ValidationError)):
        output_from_msg({"header": {"msg_type": kind}, "content": content})


READABLE = {
    "an output": ("stream", {"name": "stdout", "text": "hello"}),
    "a reply": ("execute_reply", {"status": "ok", "execution_count": 3}),
    "an error's reply": ("execute_reply", {"status": "error", "ename": "E", "evalue": ""}),
    "an aborted request's reply": ("execute_reply", {"status": "aborted"}),
}


@pytest.mark.parametrize(("kind", "content"), READABLE.values(), ids=READABLE.keys())
def test_a_message_as_the_protocol_makes_it_is_readable(kind, content):
    message = BoundedSession(key=b"secret").deserialize(_wire(kind, content))
    assert not bounded.unreadable(message)


UNREADABLE = {
    "a reply without its status": ("execute_reply", {"execution_count": 3}, {}),
    "a reply of an unknown status": ("execute_reply", {"status": "fine"}, {}),
    "a content that is a list": ("execute_reply", [1, 2], {}),
    "a parent's header that is a list": ("stream", {"name": "stdout"}, {"parent_header": [1]}),
    "a metadata that is a string": ("stream", {"name": "stdout"}, {"metadata": "m"}),
}


@pytest.mark.parametrize(("kind", "content", "changed"), UNREADABLE.values(), ids=UNREADABLE.keys())
def test_a_message_nbclient_cannot_read_is_unreadable(kind, content, changed):
    message = {**Session().msg(kind, {}), "content": content, **changed}
    assert bounded.unreadable(message)
