"""Training in several processes on one or more machines: torch.distributed (DDP) under torchrun.

``torchrun --nproc_per_node N -m hapose train STORE RUN_DIR ...`` (or ``hapose train --nproc N``,
which launches torchrun on this machine with :func:`launch_local`) starts N processes, the ranks.
Each holds the whole network, draws its share of every global batch (``train.batch_size`` windows,
split evenly), and DDP averages the gradients, so a step is the step of one process on the whole
batch up to the order of float sums. The ranks talk over gloo on CPU and NCCL on GPUs (one GPU
per process). Rank 0 alone writes the run folder (config, metrics, checkpoints, TensorBoard) and
runs validation and the progress bar.

Errors: the first rank to fail says why in one line (:func:`claim_error_report`) and torchrun ends
the others; a rank whose collective broke because another one failed stays silent
(:class:`PeerStoppedError`).
"""

from __future__ import annotations

import logging
import os
import signal
import sys
from collections.abc import Sequence
from dataclasses import dataclass

from hapose.errors import ConfigError, HaposeError

logger = logging.getLogger(__name__)

#: Set by ``hapose train --nproc`` for the processes it launches: the launcher prints the line of
#: an interrupted run once, and a rank does not.
LAUNCHED_ENV = "HAPOSE_TRAIN_LAUNCHED"
#: The key of the first rank's error in torchrun's store.
_ERROR_KEY = "hapose/train/error"


class PeerStoppedError(HaposeError):
    """A collective of this rank failed because another rank stopped with an error, which that
    rank reports; this one ends quietly."""


def under_torchrun() -> bool:
    """Whether this process is a rank started by torchrun (or another launcher that sets
    ``RANK`` and ``WORLD_SIZE``)."""
    return "RANK" in os.environ and "WORLD_SIZE" in os.environ


@dataclass(frozen=True)
class Ranks:
    """This process's place among the ranks of a run: ``rank`` of ``world_size``, ``local_rank``
    on its machine; ``distributed`` when a process group joins them (under torchrun, even of one
    process)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    distributed: bool = False

    @property
    def is_main(self) -> bool:
        """Rank 0, which writes the run folder."""
        return self.rank == 0

    @classmethod
    def from_env(cls) -> Ranks:
        """The ranks torchrun's environment gives (a single process outside it)."""
        if not under_torchrun():
            return cls()
        rank = int(os.environ["RANK"])
        return cls(rank, int(os.environ["WORLD_SIZE"]), int(os.environ.get("LOCAL_RANK", rank)), True)


def local_batch_size(batch_size: int, processes: int) -> int:
    """Windows a rank draws per step: ``batch_size`` split evenly over ``processes``.

    Raises:
        ConfigError: ``batch_size`` is not a multiple of ``processes``.
    """
    if batch_size % processes:
        lower, upper = batch_size // processes * processes, (batch_size // processes + 1) * processes
        options = " or ".join(str(b) for b in (lower, upper) if b)
        raise ConfigError(
            f"train.batch_size {batch_size} cannot be split over {processes} processes; give a multiple of "
            f"{processes} (--set train.batch_size={options}) or another number of processes"
        )
    return batch_size // processes


def start(device: str) -> Ranks:
    """Join the process group of torchrun's ranks (gloo on ``cpu``, NCCL on ``cuda``, where rank
    ``local_rank`` takes GPU ``local_rank`` as its current device) and wait for all of them; a
    single process outside torchrun joins nothing.

    Raises:
        ConfigError: more processes on this machine than it has GPUs, on ``cuda``.
    """
    ranks = Ranks.from_env()
    if not ranks.distributed:
        return ranks
    import torch
    import torch.distributed as dist

    if device == "cuda":
        gpus = torch.cuda.device_count()
        local = int(os.environ.get("LOCAL_WORLD_SIZE", ranks.world_size))
        if ranks.local_rank >= gpus:
            raise ConfigError(
                f"{local} training processes on this machine need a GPU each on --device cuda, and torch sees "
                f"{gpus}; start at most {gpus} (--nproc {gpus}) or train on --device cpu"
            )
        torch.cuda.set_device(ranks.local_rank)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device == "cuda" else "gloo")
    dist.barrier()  # every rank is past its checks (NCCL connects lazily, at the first collective)
    return ranks


def stop(ranks: Ranks) -> None:
    """Leave the process group (after a run that ended well: on an error the process exits as
    it is, so that its peers see it go only after it has reported)."""
    if ranks.distributed:
        import torch.distributed as dist

        if dist.is_initialized():
            dist.destroy_process_group()


class StepSampler:
    """The item indices of steps ``start, ..., stop - 1`` that one rank draws.

    Item i of the random-window dataset belongs to the global batch of step ``i // batch_size``
    (its windows depend on (seed, i) alone), and rank r of N draws the r-th of its N equal
    parts. One process (N = 1) draws every item in order; any N draws the same windows per step,
    so a run resumes at its step with any number of processes.
    """

    def __init__(self, start: int, stop: int, batch_size: int, rank: int = 0, processes: int = 1):
        self.start, self.stop, self.batch_size = start, stop, batch_size
        self.share = local_batch_size(batch_size, processes)
        self.offset = rank * self.share

    def __iter__(self):
        for step in range(self.start, self.stop):
            first = step * self.batch_size + self.offset
            yield from range(first, first + self.share)

    def __len__(self) -> int:
        return (self.stop - self.start) * self.share


def all_mean(values: Sequence[float], device: str) -> list[float]:
    """The mean over the ranks of each of ``values`` (one all-reduce)."""
    import torch
    import torch.distributed as dist

    t = torch.tensor(list(values), dtype=torch.float64, device=device)
    dist.all_reduce(t)
    return (t / dist.get_world_size()).tolist()


def all_gather(value) -> list:
    """Every rank's ``value`` (a picklable object), in rank order."""
    import torch.distributed as dist

    out = [None] * dist.get_world_size()
    dist.all_gather_object(out, value)
    return out


def _store():
    """A client of torchrun's store (the agent's, at ``MASTER_ADDR:MASTER_PORT``), or None."""
    from datetime import timedelta

    import torch.distributed as dist

    try:
        return dist.TCPStore(os.environ["MASTER_ADDR"], int(os.environ["MASTER_PORT"]), is_master=False,
                             timeout=timedelta(seconds=5))
    except Exception:  # no store to reach: every rank reports for itself
        return None


def claim_error_report() -> bool:
    """Whether this rank should print its error: outside torchrun always; under it, when no
    other rank reported one before (the first error is the cause, what follows are its effects),
    or when torchrun's store cannot be reached."""
    if not under_torchrun():
        return True
    store = _store()
    if store is None:
        return True
    mine = f"rank {os.environ['RANK']}"
    try:
        return store.compare_set(_ERROR_KEY, "", mine).decode() == mine
    except Exception:
        return True


def another_rank_failed() -> bool:
    """Whether another rank of this run reported an error (:func:`claim_error_report`)."""
    if not under_torchrun():
        return False
    store = _store()
    try:
        return store is not None and store.check([_ERROR_KEY])
    except Exception:
        return False


def threads_per_process(processes: int) -> int:
    """CPU threads each of ``processes`` ranks gets on this machine (torch's intra-op threads)."""
    return max(1, (os.cpu_count() or 1) // processes)


def launch_local(processes: int, argv: Sequence[str]) -> int:
    """Run ``python -m hapose ARGV`` as ``processes`` ranks on this machine through torchrun
    (``torch.distributed.run --standalone``) and wait for them; returns the exit code to end with.

    The ranks print their own output; the first rank's error line is the run's (exit code 2),
    and torchrun ends the other ranks. ``OMP_NUM_THREADS`` (unless set) shares this machine's
    cores among the ranks. torchrun's own log lines are silenced.

    Raises:
        KeyboardInterrupt: Ctrl-C (or SIGTERM) reached this process; the ranks were stopped.
        HaposeError: a rank was killed by a signal (out of memory, say).
    """
    from torch.distributed.elastic.multiprocessing.api import SignalException
    from torch.distributed.elastic.multiprocessing.errors import ChildFailedError
    from torch.distributed.run import get_args_parser, run

    args = get_args_parser().parse_args(
        ["--standalone", "--nproc_per_node", str(processes), "--max_restarts", "0", "-m", "hapose", *argv]
    )
    env = {LAUNCHED_ENV: "1"}
    if "OMP_NUM_THREADS" not in os.environ:
        env["OMP_NUM_THREADS"] = str(threads_per_process(processes))
    saved_env = {k: os.environ.get(k) for k in env}
    # torchrun installs handlers that it leaves behind; a library caller keeps its own
    signals = [getattr(signal, s) for s in ("SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT") if hasattr(signal, s)]
    saved_handlers = {s: signal.getsignal(s) for s in signals}
    disabled = logging.root.manager.disable
    os.environ.update(env)
    logging.disable(logging.ERROR)  # torchrun's warnings and its report of a failed rank
    try:
        run(args)
        return 0
    except SignalException:
        raise KeyboardInterrupt from None
    except ChildFailedError as exc:
        # The ranks torchrun ended once one failed died of its SIGTERM, maybe within the same
        # second as the failed one: the cause is an exit code, else a signal other than that.
        def cause(item):
            rank, failure = item
            return (failure.exitcode <= 0, failure.exitcode == -signal.SIGTERM, failure.timestamp, rank)

        rank, failure = min(exc.failures.items(), key=cause)
        if failure.exitcode < 0:
            name = failure.signal_name()
            raise HaposeError(
                f"training process of rank {rank} was killed by {name} (out of memory?); lower train.batch_size "
                "or the number of processes, or see the output above"
            ) from None
        return failure.exitcode
    finally:
        logging.disable(disabled)
        for k, v in saved_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        for s, h in saved_handlers.items():
            if h is not None:
                signal.signal(s, h)
        sys.stdout.flush()
