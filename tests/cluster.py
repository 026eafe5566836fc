"""A dask.distributed cluster of separate processes on loopback, started with the ``dask scheduler``
and ``dask worker`` commands that docs/scale-out.md gives, and the hapose commands run on it there
(tests/docs/test_scale_out_doc.py checks the page against them)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

#: The venv's ``dask`` command, the one beside this Python.
DASK = Path(sys.executable).parent / "dask"


def scheduler_command(scheduler_file: str | Path) -> list[str]:
    """``dask scheduler`` on a free loopback port that writes its address to ``scheduler_file``."""
    return ["dask", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
            "--scheduler-file", str(scheduler_file)]


def worker_command(scheduler_file: str | Path, name: str) -> list[str]:
    """One single-threaded ``dask worker`` process (and its nanny) named ``name`` on loopback."""
    return ["dask", "worker", "--scheduler-file", str(scheduler_file), "--host", "127.0.0.1", "--nthreads", "1",
            "--nworkers", "1", "--no-dashboard", "--name", name]


def preprocess_args(drive: str | Path, store: str | Path) -> list[str]:
    """The ``hapose preprocess`` the cluster tests run, before its ``--scheduler ADDRESS``: 00 and 07
    of the KITTI sample (21 scans, 6 shards) with the fast preset."""
    return ["preprocess", str(drive), str(store), "--sequences", "00,07", "--config", "fast", "--quiet"]


def baseline_args(drive: str | Path, out: str | Path) -> list[str]:
    """The ``hapose baseline open3d-multiway`` the cluster tests run, before its ``--scheduler
    ADDRESS``: 07 of the sample in two windows of 6 scans, at 1 m voxels."""
    return ["baseline", "open3d-multiway", str(drive), str(out), "--sequences", "07", "--window", "6",
            "--voxel-size", "1.0", "--quiet"]


@dataclass
class DaskCluster:
    """A running cluster, as :func:`start_cluster` yields it.

    Attributes:
        address: the scheduler's ``tcp://127.0.0.1:PORT``.
        client: a client of it (not the default client).
        workers: worker name -> its ``dask worker`` process (the nanny, leader of its own group).
        worker_address: worker name -> the address the scheduler knows it by.
    """

    address: str
    client: object
    workers: dict[str, subprocess.Popen] = field(default_factory=dict)
    worker_address: dict[str, str] = field(default_factory=dict)

    def processing(self, name: str) -> list[str]:
        """The keys of the tasks the scheduler has given worker ``name``."""
        addr = self.worker_address[name]
        return list(self.client.processing([addr]).get(addr, ()))

    def executed(self) -> dict[str, int]:
        """Per live worker name, the tasks it has run."""
        counts = self.client.run(lambda dask_worker: dask_worker.state.executed_count)
        names = {a: n for n, a in self.worker_address.items()}
        return {names[a]: c for a, c in counts.items()}

    def kill_worker(self, name: str) -> None:
        """SIGKILL worker ``name`` and its nanny at once, as when its machine dies."""
        proc = self.workers[name]
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def _logs(folder: Path) -> str:
    return "\n".join(f"--- {p.name}\n{p.read_text()[-2000:]}" for p in sorted(folder.glob("*.log")))


@contextlib.contextmanager
def start_cluster(folder: Path, n_workers: int = 2, timeout: float = 60.0):
    """Start a scheduler and ``n_workers`` workers (``worker-0``, ...) as processes, each in a
    session of its own, wait until every worker is connected and yield a :class:`DaskCluster`;
    every process is stopped at the end, whatever happened."""
    from distributed import Client

    folder.mkdir(parents=True, exist_ok=True)
    scheduler_file = folder / "scheduler.json"
    # The commands as the docs give them, run with this venv's dask; each worker runs in its own
    # folder, where it keeps its scratch space.
    env = {**os.environ, "PATH": f"{DASK.parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    procs: list[subprocess.Popen] = []

    def spawn(cmd: list[str], log: str, cwd: Path) -> subprocess.Popen:
        cwd.mkdir(exist_ok=True)
        with open(folder / log, "w") as out:
            proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True)
        procs.append(proc)
        return proc

    client = None
    try:
        spawn(scheduler_command(scheduler_file), "scheduler.log", folder)
        deadline = time.monotonic() + timeout
        address = None
        while address is None:
            if time.monotonic() > deadline or procs[0].poll() is not None:
                raise RuntimeError(f"the dask scheduler did not start\n{_logs(folder)}")
            with contextlib.suppress(FileNotFoundError, ValueError):  # not yet written, or half
                address = json.loads(scheduler_file.read_text())["address"]
            time.sleep(0.05)
        names = [f"worker-{i}" for i in range(n_workers)]
        workers = {n: spawn(worker_command(scheduler_file, n), f"{n}.log", folder / n) for n in names}
        client = Client(address, set_as_default=False, timeout=timeout)
        try:
            client.wait_for_workers(n_workers, timeout=max(deadline - time.monotonic(), 1.0))
        except TimeoutError:
            raise RuntimeError(f"{n_workers} dask workers did not connect\n{_logs(folder)}") from None
        info = client.scheduler_info(n_workers=-1)["workers"]
        yield DaskCluster(address, client, workers, {w["name"]: a for a, w in info.items()})
    finally:
        if client is not None:
            client.close()
        for proc in reversed(procs):  # the workers first: a worker outliving its scheduler waits for it
            _stop(proc)
