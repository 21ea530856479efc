"""A single-node Slurm cluster for the tests: munged, slurmctld and slurmd on this machine, each
started in the foreground from a configuration written in a temporary folder (ports of its own,
its state and logs there), and stopped by its process id. Root only: slurmd starts the jobs as
their users."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import time
from pathlib import Path

DAEMONS = ("munged", "slurmctld", "slurmd")
PACKAGES = "slurm-wlm munge"  # Debian's
READY_WITHIN = 60.0  # seconds for the node to be idle


def slurm_problem() -> str | None:
    """Why no cluster can be started here (None when one can)."""
    missing = [d for d in (*DAEMONS, "sbatch", "sinfo", "mungekey") if shutil.which(d) is None]
    if missing:
        return f"Slurm is not installed (no {', '.join(missing)})"
    if os.geteuid() != 0:
        return "a Slurm cluster needs root here (SlurmUser=root)"
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


CONFIG = """\
ClusterName=labkit
SlurmctldHost={host}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket={folder}/munge.socket
CredType=cred/munge
StateSaveLocation={folder}/state
SlurmdSpoolDir={folder}/spool
SlurmctldPidFile={folder}/slurmctld.pid
SlurmdPidFile={folder}/slurmd.pid
SlurmctldLogFile={folder}/slurmctld.log
SlurmdLogFile={folder}/slurmd.log
SlurmctldPort={ctld_port}
SlurmdPort={d_port}
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
MpiDefault=none
ReturnToService=2
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
NodeName={host} CPUs={cpus} RealMemory={memory} State=UNKNOWN
PartitionName=test Nodes={host} Default=YES MaxTime=INFINITE State=UP
"""


class SlurmCluster:
    """The cluster, started; `env` is what its commands (sbatch, squeue) need."""

    def __init__(self, folder: Path, cpus: int, memory_mib: int) -> None:
        self.folder = folder
        self.processes: list[subprocess.Popen] = []
        for name in ("state", "spool"):
            (folder / name).mkdir(parents=True, exist_ok=True)
        self.config = folder / "slurm.conf"
        host = socket.gethostname().split(".")[0]
        self.config.write_text(
            CONFIG.format(
                host=host,
                folder=folder,
                ctld_port=_free_port(),
                d_port=_free_port(),
                cpus=cpus,
                memory=memory_mib,
            )
        )
        self.env = {**os.environ, "SLURM_CONF": str(self.config)}

    def start(self) -> None:
        key = self.folder / "munge.key"
        subprocess.run(["mungekey", "--create", f"--keyfile={key}"], check=True)
        key.chmod(0o600)
        self._daemon(
            "munged",
            "--foreground",
            "--force",  # (its folder is under a world-writable /tmp)
            f"--socket={self.folder}/munge.socket",
            f"--key-file={key}",
            f"--pid-file={self.folder}/munged.pid",
            f"--log-file={self.folder}/munged.log",
            f"--seed-file={self.folder}/munged.seed",
        )
        self._wait_for(lambda: (self.folder / "munge.socket").exists(), "munged's socket")
        self._daemon("slurmctld", "-D", "-c", "-f", str(self.config))
        self._daemon("slurmd", "-D", "-f", str(self.config))
        self._wait_for(self._idle, "the node to be idle")

    def _daemon(self, *argv: str) -> None:
        log = (self.folder / f"{argv[0]}.out").open("wb")
        self.processes.append(
            subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=self.env)
        )

    def _idle(self) -> bool:
        done = subprocess.run(
            ["sinfo", "--noheader", "--format=%t"], capture_output=True, text=True, env=self.env
        )
        return done.returncode == 0 and done.stdout.strip() == "idle"

    def _wait_for(self, ready, what: str) -> None:
        deadline = time.monotonic() + READY_WITHIN
        while not ready():
            dead = [p.args[0] for p in self.processes if p.poll() is not None]
            if dead or time.monotonic() > deadline:
                raise RuntimeError(f"waiting for {what}: {dead or 'timed out'}\n{self.logs()}")
            time.sleep(0.2)

    def logs(self) -> str:
        return "\n".join(
            f"--- {p.name}\n{p.read_text(errors='replace')[-2000:]}"
            for p in sorted(self.folder.glob("*.out")) + sorted(self.folder.glob("*.log"))
        )

    def sbatch(self, *argv: str, env: dict[str, str] | None = None, timeout: float = 900):
        return subprocess.run(
            ["sbatch", *argv],
            capture_output=True,
            text=True,
            timeout=timeout,
            env={**(env or os.environ), "SLURM_CONF": str(self.config)},
        )

    def stop(self) -> list[str]:
        """Stop every daemon it started, by its process id; the names of any still alive."""
        for process in reversed(self.processes):
            if process.poll() is None:
                process.terminate()
        alive = []
        for process in self.processes:
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
            if process.poll() is None:
                alive.append(str(process.args[0]))
        return alive
