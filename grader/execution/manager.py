"""jupyter_client's kernel manager and client, adapted to a sandboxed kernel: the kernel started
inside bubblewrap's sandbox (or forked into it by the zygote), reached through the sandbox's first
process, ready as soon as it answers."""

from __future__ import annotations

import asyncio
import json
import math
import os
import queue
import sys
import time
import uuid
from pathlib import Path
from typing import Any

import zmq
from jupyter_client.asynchronous import AsyncKernelClient
from jupyter_client.connect import channel_socket_types
from jupyter_client.kernelspec import KernelSpec
from jupyter_client.manager import AsyncKernelManager
from jupyter_client.provisioning import LocalProvisioner
from jupyter_client.session import Session
from traitlets import Bool, Dict, DottedObjectName, Integer, List, Type, Unicode, default

from grader.execution import zygote
from grader.execution.bounded import (
    MAX_FRAME_BYTES,
    MAX_IOPUB_FRAME_BYTES,
    UNREAD_FRAME_BYTES,
    UNREAD_QUEUE,
    BoundedChannel,
    BoundedSession,
)
from grader.execution.bwrap import sandbox_view
from grader.execution.isolation import PYTHON

# The kernel every grading runs: ipykernel on the grader's own interpreter, the one whose folders
# the sandbox shows (python_dirs), whatever kernel specs the machine has installed.
KERNEL_ARGV = (PYTHON, "-m", "ipykernel_launcher", "-f", "{connection_file}")


def bounded_socket(
    context: zmq.Context, url: str, channel: str, identity: bytes | None
) -> zmq.Socket:
    """jupyter_client's socket of `channel`, connected to `url`, with ZeroMQ's bounds on what it
    holds set before it connects (a connection takes its options then): a message of the shell
    channel or IOPub larger than bounded.MAX_FRAME_BYTES (MAX_IOPUB_FRAME_BYTES) is refused; on
    the channels the grader never reads (stdin, control), UNREAD_FRAME_BYTES a message and
    UNREAD_QUEUE messages (the kernel's side drops the rest)."""
    sock = context.socket(channel_socket_types[channel])
    sock.linger = 1000
    if channel in ("shell", "iopub"):
        most = MAX_IOPUB_FRAME_BYTES if channel == "iopub" else MAX_FRAME_BYTES
        sock.setsockopt(zmq.MAXMSGSIZE, most)
    else:
        sock.setsockopt(zmq.MAXMSGSIZE, UNREAD_FRAME_BYTES)
        sock.setsockopt(zmq.RCVHWM, UNREAD_QUEUE)
    if identity:
        sock.identity = identity
    sock.connect(url)
    return sock


class PromptKernelClient(AsyncKernelClient):
    """jupyter_client's client, but ready as soon as the kernel has answered, and refusing any
    message larger than bounded.MAX_FRAME_BYTES (ZeroMQ's `maxmsgsize`).

    jupyter_client's `wait_for_ready` ends by reading IOPub until it has been silent for 0.2 s: a
    fifth of a second of idle kernel in every grading's start. Here what IOPub already holds is
    drained, without waiting for more: nbclient reads only the messages of its own requests.
    """

    def _create_connected_socket(self, channel: str, identity: bytes | None = None) -> zmq.Socket:
        """jupyter_client's, bounded (`bounded_socket`)."""
        if self.curve_publickey is not None:  # never in a grading: jupyter_client's own then
            return super()._create_connected_socket(channel, identity)
        return bounded_socket(self.context, self._make_url(channel), channel, identity)

    shell_channel_class = Type(BoundedChannel)
    iopub_channel_class = Type(BoundedChannel)

    async def wait_for_ready(self, timeout: float | None = None) -> None:  # type: ignore[override]
        deadline = time.monotonic() + (math.inf if timeout is None else timeout)
        while True:
            self.kernel_info()
            try:
                reply = await self.shell_channel.get_msg(timeout=1)
            except queue.Empty:
                reply = None
            if reply is not None and reply["msg_type"] == "kernel_info_reply":
                try:  # IOPub connected too? (its status messages of this request arrive)
                    await self.iopub_channel.get_msg(timeout=0.2)
                except queue.Empty:
                    pass
                else:
                    self._handle_kernel_info_reply(reply)
                    break
            if not await self._async_is_alive():
                raise RuntimeError("Kernel died before replying to kernel_info")
            if time.monotonic() > deadline:
                raise RuntimeError(f"Kernel didn't respond in {timeout:g} seconds")
        while True:
            try:
                await self.iopub_channel.get_msg(timeout=0)
            except queue.Empty:
                return


class SandboxedKernelManager(AsyncKernelManager):
    """A kernel manager that starts the kernel inside the grading's sandbox.

    `sandbox_argv` (bubblewrap's command line) is put before the kernel's command; interrupts then
    travel as messages on the control channel (a signal would reach bubblewrap, not the kernel).
    The kernel's sockets are in the sandbox's own folder: once it has started, the grader's client
    reaches them through the sandbox's first process (`sandbox_init`, from bubblewrap's
    --info-fd). The connection file is handed to the kernel's user when it runs as another one.
    """

    sandbox_argv = List(Unicode(), help="command line the kernel's command is wrapped in").tag(
        config=True
    )
    launch_prefix = List(
        Unicode(), help="what bubblewrap's command line starts with (resources.joining_prefix)"
    ).tag(config=True)
    interrupt_by_message = Bool(False, help="interrupt through the control channel").tag(
        config=True
    )
    kernel_uid = Integer(-1, help="uid the kernel runs as (-1: the grader's own)").tag(config=True)
    kernel_gid = Integer(-1, help="gid the kernel runs as").tag(config=True)
    zygote = Unicode("", help="a zygote's socket: the kernel is forked from it").tag(config=True)
    kernel_env = Dict(help="the kernel's environment, for a zygote's kernel").tag(config=True)
    kernel_cwd = Unicode("", help="the kernel's working directory, for a zygote's").tag(config=True)
    cgroup_procs = List(Unicode(), help="the grading's cgroup, for a zygote's kernel").tag(
        config=True
    )
    kernel_rlimits = Dict(help="rlimits (resource number: value), for a zygote's kernel").tag(
        config=True
    )
    client_class = DottedObjectName("grader.execution.manager.PromptKernelClient")
    client_factory = Type(PromptKernelClient, klass=AsyncKernelClient)
    sandbox_init = 0  # the sandbox's first process, once started (0: not sandboxed)

    @property
    def kernel_spec(self) -> KernelSpec:
        """The grader's own kernel (KERNEL_ARGV), never looked up: jupyter_client's lookup imports
        IPython into the grader to find the kernel folders, about 0.4 s before every kernel's
        launch, and an installed `python3` spec could name an interpreter the sandbox hides."""
        if self._kernel_spec is None:
            self._kernel_spec = KernelSpec(
                argv=list(KERNEL_ARGV),
                display_name="Python 3 (ipykernel)",
                language="python",
                interrupt_mode="signal",  # "message" in a sandbox: see _async_pre_start_kernel
            )
        return self._kernel_spec

    def _create_connected_socket(self, channel: str, identity: bytes | None = None) -> zmq.Socket:
        """jupyter_client's, bounded (`bounded_socket`): the manager's own is the control socket
        its interrupts go by, whose replies it never reads."""
        if self.curve_publickey is not None:  # never in a grading: jupyter_client's own then
            return super()._create_connected_socket(channel, identity)
        return bounded_socket(self.context, self._make_url(channel), channel, identity)

    @default("session")
    def _bounded_session(self) -> Session:
        """The manager's and its client's session: oversized contents are never parsed."""
        return BoundedSession(parent=self)

    async def _async_wait(self, pollinterval: float = 0.1) -> None:
        """After a kill, jupyter_client looks every 0.1 s whether the kernel is gone: at least a
        tenth of a second at the end of every grading. A killed kernel is gone within milliseconds."""
        await super()._async_wait(pollinterval=min(pollinterval, 0.01))

    async def _async_pre_start_kernel(self, **kw: Any) -> tuple[list[str], dict[str, Any]]:
        if self.provisioner is None:  # jupyter_client's local one, as its factory would choose for
            # this spec, but without the factory's scan of every installed distribution's entry
            # points (0.05 s before each kernel's launch, in every grading of a batch too)
            self.kernel_id = self.kernel_id or kw.pop("kernel_id", str(uuid.uuid4()))
            self.provisioner = LocalProvisioner(
                kernel_id=self.kernel_id, kernel_spec=self.kernel_spec, parent=self
            )
        cmd, kw = await super()._async_pre_start_kernel(**kw)
        if self.kernel_uid >= 0:
            os.chown(self.connection_file, self.kernel_uid, self.kernel_gid)
        if self.interrupt_by_message and self.kernel_spec is not None:
            self.kernel_spec.interrupt_mode = "message"
        return cmd, kw

    async def _async_launch_kernel(self, kernel_cmd: list[str], **kw: Any) -> None:
        """Under bubblewrap: with a zygote, bubblewrap builds the sandbox around a placeholder and
        the zygote forks the kernel into it; when the zygote cannot, or without one, the kernel
        starts afresh in a sandbox of its own. Either way the client then connects through the
        sandbox's first process."""
        if not self.sandbox_argv:
            await super()._async_launch_kernel(kernel_cmd, **kw)
            return
        if self.zygote:
            try:
                await self._launch_from_zygote(kernel_cmd, **kw)
                return
            except Exception as error:  # noqa: BLE001 - any failure: the fresh start below
                why = f"{type(error).__name__}: {error}"
                print(f"grader: a kernel starts afresh: {why}", file=sys.stderr)
                if self.provisioner is not None and self.provisioner.has_process:
                    await self.provisioner.kill()
                    await self.provisioner.wait()
        info, init = await self._launch_sandboxed(kernel_cmd, **kw)
        self._connect_through(info, init)

    async def _launch_sandboxed(self, command: list[str], **kw: Any) -> tuple[dict, int]:
        """bubblewrap running `command` in the sandbox; the connection info, and the PID of the
        sandbox's first process."""
        assert self.provisioner is not None
        with _Pipe() as told:  # bubblewrap's --info-fd
            bwrap, *rest = self.sandbox_argv
            argv = [*self.launch_prefix, bwrap, "--info-fd", str(told.write), *rest, *command]
            info = await self.provisioner.launch_kernel(argv, pass_fds=(told.write,), **kw)
            told.handed_over(told.write)
            init = json.loads(await asyncio.to_thread(_read_all, told.read))["child-pid"]
        return info, int(init)

    def _connect_through(self, info: dict, init: int) -> None:
        """Take the launch's connection info, then point this manager's client at the sockets as
        the grader reaches them: inside the sandbox whose first process is `init`."""
        self._reconcile_connection_info(info)
        self.sandbox_init = init
        self.ip = str(sandbox_view(init, Path(self.ip)))

    async def _launch_from_zygote(self, kernel_cmd: list[str], **kw: Any) -> None:
        if kernel_cmd[1:3] != ["-m", "ipykernel_launcher"]:
            raise zygote.ZygoteError(f"not an ipykernel command: {kernel_cmd}")
        with _Pipe() as told:  # the placeholder's input: the kernel's PID, once it has one
            info, init = await self._launch_sandboxed(
                zygote.placeholder_command(), **{**kw, "stdin": told.read}
            )
            told.handed_over(told.read)
            target = await asyncio.to_thread(zygote.placeholder_of, init)
            pid = await asyncio.to_thread(
                zygote.request_kernel,
                self.zygote,
                target,
                kernel_cmd[3:],
                self.kernel_env,
                self.kernel_cwd,
                list(self.cgroup_procs),
                {int(k): int(v) for k, v in self.kernel_rlimits.items()},
            )
            inside = zygote.kernel_in_sandbox(pid)
            if inside is not None:  # (else it has ended: the placeholder ends at end of input)
                os.write(told.write, f"{inside}\n".encode())
        self._connect_through(info, init)


class _Pipe:
    """An OS pipe for a child: `handed_over` closes the end the child was given once it has it;
    leaving the `with` closes whatever is still open, whatever happened."""

    def __init__(self) -> None:
        self.read, self.write = os.pipe()
        self._open = {self.read, self.write}

    def handed_over(self, fd: int) -> None:
        os.close(fd)
        self._open.discard(fd)

    def __enter__(self) -> _Pipe:
        return self

    def __exit__(self, *exc: object) -> None:
        for fd in self._open:
            os.close(fd)
        self._open.clear()


def _read_all(fd: int) -> bytes:
    data = b""
    while chunk := os.read(fd, 4096):
        data += chunk
    return data
