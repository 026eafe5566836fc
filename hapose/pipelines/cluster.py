"""The dask.distributed cluster the parallel pipelines (``hapose preprocess``, ``hapose baseline``)
run on: a local cluster of single-threaded worker processes, capped at the cores this process may
use, or an existing scheduler checked before anything is read or written. Worker processes start
with SIGINT blocked, so Ctrl-C reaches only the driver, which stops the cluster.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
from collections.abc import Iterator
from typing import Any

from hapose.errors import ConfigError

logger = logging.getLogger(__name__)


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def resolve_workers(workers: int | None) -> int:
    """Local workers for ``workers`` asked (``None``: all cores): more than the cores would only
    make dask warn about starved processes, so they are capped there with one warning."""
    cores = default_workers()
    if workers is None:
        return cores
    if workers > cores:
        logger.warning(
            "--workers %d exceeds the %d core%s this process may use; capped at %d",
            workers, cores, "" if cores == 1 else "s", cores,
        )
        return cores
    return workers


@contextlib.contextmanager
def _sigint_blocked() -> Iterator[None]:
    """Block SIGINT in this thread while worker processes start, so that they and the cluster's
    threads inherit the block: Ctrl-C then reaches only the driver, which stops the cluster,
    instead of printing a traceback from every worker. A Ctrl-C meanwhile is delivered after."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    from multiprocessing import resource_tracker

    # The first spawned process starts multiprocessing's resource tracker, which unblocks SIGINT
    # in the thread that started it (the cluster's event loop): start it here, beforehand.
    resource_tracker.ensure_running()
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def check_scheduler(address: str) -> None:
    """Check that a dask scheduler answers at ``address`` (``tcp://HOST:PORT``), before anything
    is read or written: a client that cannot connect waits out its whole timeout, and then
    fails noisily once more when it is collected.

    Raises:
        ConfigError: a malformed address, or nothing listening there.
    """
    import socket

    from distributed.comm.addressing import get_address_host_port

    try:
        host, port = get_address_host_port(address)
    except ValueError as exc:
        raise ConfigError(f"--scheduler {address}: {exc}; give the scheduler's address, tcp://HOST:PORT") from None
    try:
        socket.create_connection((host, port), timeout=10).close()
    except OSError as exc:
        raise ConfigError(
            f"--scheduler {address}: no dask scheduler answers there ({exc.strerror or exc}); start one with "
            "'dask scheduler' (docs/scale-out.md) or give the address it printed"
        ) from None


@contextlib.contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None) -> Iterator[Any]:
    """A dask.distributed client: a local cluster of ``workers`` single-threaded processes
    (capped at the cores, :func:`resolve_workers`), or the existing cluster at ``scheduler``
    (``tcp://HOST:PORT``)."""
    from distributed import Client, LocalCluster

    if scheduler:
        check_scheduler(scheduler)
        with Client(scheduler) as client:
            yield client
        return
    n = resolve_workers(workers)
    dask_log = logging.getLogger("distributed")
    level = dask_log.level
    try:
        with contextlib.ExitStack() as stack:
            with _sigint_blocked():
                cluster = stack.enter_context(
                    LocalCluster(
                        n_workers=n,
                        threads_per_worker=1,
                        processes=True,
                        dashboard_address="127.0.0.1:0",  # a free local port: never clashes with a running cluster
                        silence_logs=logging.ERROR,
                    )
                )
                client = stack.enter_context(Client(cluster))
            try:
                yield client
            except KeyboardInterrupt:
                # Ctrl-C: the futures in flight are cancelled and the scheduler may log at ERROR
                # that it could not gather them; the one line the CLI prints says it all.
                dask_log.setLevel(logging.CRITICAL)
                raise
            except BaseException:
                # Stopped half-way (Ctrl-C, an error): the workers may be mid-task, and distributed
                # warns about each one it has to kill; the caller reports what happened.
                dask_log.setLevel(logging.ERROR)
                raise
    finally:
        dask_log.setLevel(level)
