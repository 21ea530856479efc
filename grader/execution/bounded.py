"""What the grader keeps of a kernel's output is bounded as it arrives, whatever the channel.

Three bounds, from the wire inwards:

- a message larger than MAX_FRAME_BYTES (IOPub's: MAX_IOPUB_FRAME_BYTES) is refused by ZeroMQ before
  it is read (`maxmsgsize` on the grader's sockets: the connection is made again, the message
  lost; an error's reply, on the shell channel, still says which error it was); messages are
  received without a copy (`BoundedChannel`); on the channels the grader never reads (stdin,
  control), UNREAD_FRAME_BYTES a message and UNREAD_QUEUE messages are all ZeroMQ keeps (a cell
  that sent 600 MB to the grader's stdin and control sockets took its memory 600 MB up);
- a message's content larger than MAX_CONTENT_BYTES is never parsed: `BoundedSession` checks its
  signature, then hands nbclient a summary of it (its kind, its error's name, no text), with the
  bytes dropped counted (`DROPPED`);
- of what is parsed, the outputs a cell keeps are bounded by `OutputBound`: CELL_OUTPUT_BYTES a cell
  and GRADING_OUTPUT_BYTES a grading; the rest is counted and dropped. An error output is always
  kept, cut short, so that the cell's error (and the function it was in) is still known. A
  display's update (`update_display`) counts as a new output of the cell that sends it.

An output message that is not an output of nbformat's schema (`display({"text/plain": 5},
raw=True)`, or anything a cell sends on the kernel's own socket) is dropped and counted
(`OutputBound.malformed`), as is any message nbclient cannot read (`unreadable`: dropped by the
channel that receives it, an execute reply of the cell's own without a status, a header that is no
object): it costs its output, never the grading. Outputs are checked by a validator compiled from
nbformat's own schema (`output_node`): nbformat's `output_from_msg` checks each one with
jsonschema, 0.6 ms an output.

Raw writes to file descriptors 1 and 2 reach the grader the same way: ipykernel forwards them as
stream messages (the kernel process's own stdout and stderr go to /dev/null, see kernel.py).
"""

from __future__ import annotations

import functools
import importlib.resources
import json
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from queue import Empty
from typing import Any

import fastjsonschema
import nbformat
from jupyter_client.channels import AsyncZMQSocketChannel
from jupyter_client.session import Session, extract_dates

MAX_FRAME_BYTES = 256 * 2**20  # a larger message is refused by ZeroMQ
MAX_IOPUB_FRAME_BYTES = 64 * 2**20  # ... on IOPub (outputs: an error's also comes as its reply)
MAX_CONTENT_BYTES = 4 * 2**20  # a larger message's content is summarised, never parsed
# The channels the grader never reads a message of (stdin: it answers no input request; control:
# its interrupts are sent, their replies left): a message past this is refused, and past
# UNREAD_QUEUE messages ZeroMQ keeps no more
UNREAD_FRAME_BYTES = 2**16
UNREAD_QUEUE = 8
CELL_OUTPUT_BYTES = 2**20  # output kept of one cell
GRADING_OUTPUT_BYTES = 16 * 2**20  # output kept of all the cells of a grading together
ERROR_TEXT_CHARS = 2**16  # an error's message, and each of its traceback's entries, cut to this
ERROR_ENTRIES = 60  # a traceback's last entries kept
DROPPED = "grader_dropped"  # a summarised content's key: the bytes it dropped
REPLY_STATUSES = ("ok", "error", "aborted")  # an execute reply's, as the protocol has them
# An output message's content fields that its output keeps, in nbformat's order
# (nbformat.v4.output_from_msg): the rest of the content (`transient`, ...) is not the output's.
OUTPUT_FIELDS = {
    "stream": ("name", "text"),
    "display_data": ("metadata", "data"),
    "execute_result": ("metadata", "data", "execution_count"),
    "error": ("ename", "evalue", "traceback"),
}


def _field(raw: bytes | memoryview, key: str) -> Any:
    """The short string or number `key` holds in a JSON object's bytes (None when not found)."""
    match = re.search(rb'"%s":\s*("(?:[^"\\]|\\.){0,200}"|-?\d{1,12})' % key.encode(), raw)
    if match is None:
        return None
    try:
        return json.loads(match.group(1))
    except ValueError:
        return None


def summary(msg_type: str, raw: bytes | memoryview) -> dict[str, Any]:
    """A content for an oversized message: what nbclient needs of it, no text of the kernel's."""
    size = len(raw)
    if msg_type == "stream":
        name = _field(raw, "name")
        return {
            "name": name if name in ("stdout", "stderr") else "stdout",
            "text": "",
            DROPPED: size,
        }
    if msg_type in ("display_data", "execute_result", "update_display_data"):
        content: dict[str, Any] = {"data": {}, "metadata": {}, DROPPED: size}
        count = _field(raw, "execution_count")
        if msg_type == "execute_result":
            content["execution_count"] = count if isinstance(count, int) else None
        return content
    if msg_type in ("error", "execute_reply"):
        ename = _field(raw, "ename")
        content = {
            "ename": ename if isinstance(ename, str) else "Error",
            "evalue": f"(its message, {size} bytes, was dropped)",
            "traceback": [],
            DROPPED: size,
        }
        if msg_type == "execute_reply":
            count = _field(raw, "execution_count")
            status = _field(raw, "status")
            content.update(
                status=status if status in REPLY_STATUSES else "error",
                execution_count=count if isinstance(count, int) else None,
                user_expressions={},
                payload=[],
            )
        return content
    comm = _field(raw, "comm_id")
    return {"comm_id": comm if isinstance(comm, str) else "", "data": {}, DROPPED: size}


class BoundedSession(Session):
    """jupyter_client's session, but a content larger than MAX_CONTENT_BYTES (or large buffers) is
    replaced by its `summary` once the message's signature is checked: never parsed."""

    def deserialize(  # type: ignore[override]
        self, msg_list: list[Any], content: bool = True, copy: bool = True
    ) -> dict[str, Any]:
        if not content or len(msg_list) < 5:
            return super().deserialize(msg_list, content, copy)
        sizes = [len(part) for part in msg_list[4:]]
        if sum(sizes) <= MAX_CONTENT_BYTES:
            return super().deserialize(msg_list, content, copy)
        if not copy:  # the first parts as bytes (small), the rest as views: nothing copied
            msg_list = [bytes(p.bytes) for p in msg_list[:4]] + [p.buffer for p in msg_list[4:]]
        message = super().deserialize(msg_list, content=False)  # checks the signature
        message["content"] = summary(message["msg_type"], message["content"])
        message["content"][DROPPED] = sum(sizes)
        message["buffers"] = []
        message["header"] = extract_dates(message["header"])
        return message


# What reading a message raises when its frames are not one (a header without its kind, JSON that
# is not or that nests past Python's recursion limit, a date or a version that is none:
# jupyter_client's deserialize and adapt)
UNREADABLE = (ValueError, TypeError, KeyError, AttributeError, IndexError, RecursionError)


def unreadable(message: dict[str, Any]) -> bool:
    """Is `message` not what nbclient reads a message as: its header, its parent's header, its
    metadata and its content objects, an execute reply's content with a reply's status? A cell
    can send anything on the kernel's own sockets, signed with the kernel's key."""
    parts = ("header", "parent_header", "metadata", "content")
    if not all(isinstance(message.get(part), dict) for part in parts):
        return True
    kind, content = message.get("msg_type"), message["content"]
    return kind == "execute_reply" and content.get("status") not in REPLY_STATUSES


class BoundedChannel(AsyncZMQSocketChannel):
    """jupyter_client's channel, receiving without a copy (a large message is held once), and
    dropping a message nbclient could not read (`unreadable`): counted (`malformed`), its cell's
    loss (kernel.py charges it to the cell), never the grading's. nbclient reads a message's
    parent, its content and a reply's status wherever it finds them: a cell that sent a reply of
    its own without a status ended the grading, 0 points, "the notebook could not be run"."""

    malformed = 0  # messages dropped so far (each channel counts its own from here)

    async def get_msg(self, timeout: float | None = None) -> dict[str, Any]:  # type: ignore[override]
        """jupyter_client's, but the next message nbclient can read, within `timeout` if one is
        given; without one (nbclient's reading of a cell's outputs) a message is waited for by its
        receive alone: the poll before it only said that one had come, and its future cost the
        grader 0.3-0.5 ms of CPU a cell."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            if deadline is not None:
                assert self.socket is not None
                left = max(0.0, deadline - time.monotonic())
                if not await self.socket.poll(left * 1000):
                    raise Empty
            try:
                message = await self._recv()
            except UNREADABLE:
                message = None
            if message is not None and not unreadable(message):
                return message
            self.malformed += 1

    async def _recv(self, **kwargs: Any) -> dict[str, Any]:  # type: ignore[override]
        assert self.socket is not None
        msg = await self.socket.recv_multipart(copy=False)
        _, parts = self.session.feed_identities(msg, copy=False)
        return self.session.deserialize(parts, copy=False)


def output_size(output: dict[str, Any]) -> int:
    """Bytes (characters) of one output's text and data."""
    kind = output.get("output_type")
    if kind == "stream":
        return len(output.get("text", ""))
    if kind == "error":
        return len(output.get("evalue", "")) + sum(map(len, output.get("traceback", [])))
    data = output.get("data", {})
    return sum(len(v) if isinstance(v, str) else len(json.dumps(v)) for v in data.values())


def cut_error(output: dict[str, Any]) -> dict[str, Any]:
    """An error output cut short: its name, its message's start, its traceback's last entries
    (each entry's start: the frame's line, which names its function, comes first)."""
    output["evalue"] = str(output.get("evalue", ""))[:ERROR_TEXT_CHARS]
    traceback = list(output.get("traceback", []))[-ERROR_ENTRIES:]
    output["traceback"] = [str(entry)[:ERROR_TEXT_CHARS] for entry in traceback]
    return output


@functools.cache
def output_validator(kind: str) -> Callable[[Any], Any]:
    """nbformat's current schema for an output of `kind`, compiled (once a process: 3 ms)."""
    name = nbformat.v4.nbformat_schema[(None, None)]
    schema = json.loads((importlib.resources.files("nbformat.v4") / name).read_text("utf-8"))
    return fastjsonschema.compile(
        {"$ref": f"#/definitions/{kind}", "definitions": schema["definitions"]}
    )


def output_node(kind: str, content: Any) -> nbformat.NotebookNode | None:
    """The output an output message of `kind` (OUTPUT_FIELDS') makes, as nbformat's
    `output_from_msg` makes it; None when it is not a valid output of nbformat's schema."""
    if not isinstance(content, dict):
        return None
    output = {"output_type": kind, **{k: content[k] for k in OUTPUT_FIELDS[kind] if k in content}}
    try:
        output_validator(kind)(output)
    except fastjsonschema.JsonSchemaException:
        return None
    return nbformat.from_dict(output)


@dataclass
class OutputBound:
    """What one grading keeps of its cells' outputs, and what it dropped (cell index -> bytes;
    `malformed`: cell index -> messages that were not what their kind says, see the module)."""

    per_cell: int = CELL_OUTPUT_BYTES
    per_grading: int = GRADING_OUTPUT_BYTES
    kept: int = 0
    cell_kept: dict[int, int] = field(default_factory=dict)
    dropped: dict[int, int] = field(default_factory=dict)
    malformed: dict[int, int] = field(default_factory=dict)

    def admit(self, output: dict[str, Any], dropped_on_arrival: int, cell_index: int) -> bool:
        """Whether to keep `output` of the cell `cell_index` (an error always, cut short);
        `dropped_on_arrival`, bytes its message's summary already dropped."""
        if dropped_on_arrival:
            self.dropped[cell_index] = self.dropped.get(cell_index, 0) + dropped_on_arrival
        if output.get("output_type") == "error":
            cut_error(output)
            return True
        size = output_size(output)
        here = self.cell_kept.get(cell_index, 0)
        if here + size > self.per_cell or self.kept + size > self.per_grading:
            if size:
                self.dropped[cell_index] = self.dropped.get(cell_index, 0) + size
            return False
        self.cell_kept[cell_index] = here + size
        self.kept += size
        return True

    def count_malformed(self, cell_index: int, count: int = 1) -> None:
        """`count` messages of the cell `cell_index` were not what their kind says: dropped,
        counted."""
        self.malformed[cell_index] = self.malformed.get(cell_index, 0) + count

    def forget(self, cell_index: int) -> None:
        """A cell's outputs were let go: its room is free again (the grading's stays spent)."""
        self.cell_kept.pop(cell_index, None)
