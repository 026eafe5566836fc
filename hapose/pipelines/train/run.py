"""``hapose train``: a thin trainer over the zarr store.

AdamW, cosine schedule with linear warm-up, gradient clipping, mixed precision on CUDA, a seed for
determinism. ``RUN_DIR`` holds ``config.yaml`` (the resolved config), ``metrics.jsonl`` (one JSON
line per log or validation event) and ``checkpoints/`` (``step_XXXXXXX.pt`` every N steps and
``last.pt``), and with ``tensorboard=True`` ``tensorboard/`` (the metrics as TensorBoard
events). ``config.yaml``'s header and the checkpoints record the run's ``--set`` options.
``resume=True`` continues from ``last.pt`` exactly: the data of step s depend only on
(seed, s), and the optimizer, scheduler and RNG states are restored. A resumed run may have
another length (``train.steps``: the learning rate follows the schedule of the new length from the
checkpoint's step on) or device (``train.device``); any other change is refused.

Under torchrun the run is distributed (:mod:`~hapose.pipelines.train.distributed`): each rank draws
its share of every batch, DDP averages the gradients, and rank 0 alone writes ``RUN_DIR``, validates
and shows progress. The checkpoints are those of one process (the plain network's weights), so a
run resumes with any number of processes: the windows of step s do not depend on it.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from pydantic import ValidationError

import hapose
from hapose.config import dump_yaml, first_difference
from hapose.errors import HaposeError, StoreError
from hapose.pipelines.train.config import RunConfig
from hapose.pipelines.train.validation import ValidationResult

if TYPE_CHECKING:
    from torch.utils.data import Dataset

    from hapose.model import Checkpoint

logger = logging.getLogger(__name__)


@dataclass
class TrainReport:
    """What a run did: its folder, steps, last loss, time, rate (of all processes) and latest
    validation; ``rank`` of ``processes`` (rank 0 validates: the others have no validation)."""

    run_dir: Path
    steps: int
    final_loss: float
    seconds: float
    windows_per_second: float
    last_validation: ValidationResult | None = None
    rank: int = 0
    processes: int = 1


def _sequences(store, location, tcfg) -> list[str]:
    """The training sequences, after checking the store holds them and the validation ones."""
    complete = store.complete_sequences
    if not complete:
        raise StoreError(f"{location} holds no complete sequence; run 'hapose preprocess' first")
    unknown = [s for s in tcfg.val_sequences if s not in complete]
    if unknown:
        raise StoreError(f"validation sequence {unknown[0]} is not in {location}; it holds: {', '.join(complete)}")
    if tcfg.train_sequences is not None:
        train = list(tcfg.train_sequences)
    else:
        train = [s for s in complete if s not in tcfg.val_sequences]
    missing = [s for s in train if s not in complete]
    if missing:
        raise StoreError(f"training sequence {missing[0]} is not in {location}; it holds: {', '.join(complete)}")
    if not train:
        raise StoreError(f"every sequence of {location} is held out for validation; nothing is left to train on")
    return train


#: What a resumed run may change of its config (docs/training.md): the schedule's length and the
#: device. Everything else is refused.
RESUMABLE_CHANGES = ("steps", "device")


def _set_flags(set_options: Sequence[str]) -> str:
    return " ".join(f"--set {item}" for item in set_options) or "no --set"


def _config_header(set_options: Sequence[str]) -> str:
    """``config.yaml``'s header: the ``--set`` options it was resolved with (YAML comments)."""
    if not set_options:
        return ""
    lines = ["# resolved from the preset, --config and these --set options (give them again with --resume):"]
    return "\n".join([*lines, *(f"#   --set {item}" for item in set_options)]) + "\n"


def _check_resumable(ckpt: Checkpoint, path: Path, resolved: dict, store, location, set_options: Sequence[str]) -> None:
    """Refuse a checkpoint of another config (options added since it was written take their
    defaults; ``train.steps`` and ``train.device`` may change), a length that ends before the
    checkpoint's step, or another store. A config changed by other ``--set`` options than the
    checkpoint's run had says so."""
    saved = ckpt.config
    try:
        saved = RunConfig.model_validate(saved).model_dump(mode="json")
    except ValidationError:
        pass

    def fixed(cfg: dict) -> dict:
        train = cfg.get("train")
        if not isinstance(train, dict):
            return cfg
        return {**cfg, "train": {k: v for k, v in train.items() if k not in RESUMABLE_CHANGES}}

    if fixed(saved) != fixed(resolved):
        diff = first_difference(fixed(saved), fixed(resolved), "the checkpoint")
        started = ckpt.set_options
        if started != list(set_options):
            raise HaposeError(
                f"{path} was trained with another config ({diff}; the checkpoint's run had {_set_flags(started)}, "
                f"this one {_set_flags(set_options)}); resume with the same --set options or the run's own "
                "config.yaml, or start a new RUN_DIR"
            )
        raise HaposeError(
            f"{path} was trained with another config ({diff}); resume with the run's own config.yaml "
            "or start a new RUN_DIR"
        )
    step, steps = ckpt.step, resolved["train"]["steps"]
    if steps < step:
        raise HaposeError(
            f"{path} is at step {step}, past train.steps {steps}; resume with --steps {step} or more"
        )
    if ckpt.store_fingerprint != store.fingerprint:
        raise HaposeError(
            f"{path} was trained on another store (fingerprint differs from {location}); resume on the same store"
        )


def run_train(
    store_location: str | Path,
    run_dir: str | Path,
    config: RunConfig,
    *,
    resume: bool = False,
    progress: bool = True,
    set_options: Sequence[str] = (),
    tensorboard: bool = False,
    storage_options: dict | None = None,
) -> TrainReport:
    """Train the network on a store; see the module docstring for what ``run_dir`` receives.

    Args:
        store_location: the store (a folder or an fsspec URL).
        run_dir: the run folder.
        config: the resolved config (:func:`~hapose.pipelines.train.config.load_run_config`).
        resume: continue ``run_dir`` from its ``last.pt``.
        progress: show a progress bar.
        set_options: the ``--set`` options ``config`` was resolved with (``train.lr=3e-4``), kept
            in ``config.yaml``'s header and in the checkpoints, and named when a resume is refused.
        tensorboard: write the metrics also as TensorBoard events into ``run_dir/tensorboard/``.
        storage_options: the filesystem's options for a store URL (endpoint, credentials); each
            DataLoader worker opens the store with them.

    Raises:
        MissingDependencyError: ``tensorboard`` without the tensorboard package (before anything
            is read or written).
        HaposeError: an empty store, sequences too short for a window, unknown validation
            sequences, a run folder already in use, or a checkpoint from another config or store.
        ConfigError: under torchrun, a ``train.batch_size`` that the processes cannot share evenly,
            or more processes on ``cuda`` than GPUs.
    """
    from hapose.pipelines.train.hooks import require_tensorboard

    if tensorboard:
        require_tensorboard()
    import torch
    from torch.utils.data import DataLoader

    from hapose.model import HAPoseNet, read_checkpoint, resolve_device
    from hapose.pipelines.train import distributed
    from hapose.pipelines.train.data import WindowDataset, collate, raise_worker_failures
    from hapose.pipelines.train.hooks import (
        CheckpointHook,
        EMAHook,
        MetricsHook,
        MetricsLog,
        ProgressHook,
        TensorBoardHook,
        ValidationHook,
    )
    from hapose.pipelines.train.optim import build_optimizer, restart_schedule
    from hapose.pipelines.train.trainer import Trainer
    from hapose.pipelines.train.validation import blind_guesses, mean_motion, validation_windows
    from hapose.store import PoseStore

    mcfg, tcfg = config.model, config.train
    share = distributed.local_batch_size(tcfg.batch_size, distributed.Ranks.from_env().world_size)
    store = PoseStore(store_location, storage_options=storage_options)
    train_seqs = _sequences(store, store_location, tcfg)
    ds = WindowDataset(
        str(store_location), train_seqs, mcfg, augment=tcfg.augment, length=tcfg.steps * tcfg.batch_size,
        seed=tcfg.seed, storage_options=storage_options,
    )
    if not ds.strides:
        longest = max(train_seqs, key=lambda s: store.sequence(s).num_scans)
        raise StoreError(
            f"no training sequence of {store_location} has {mcfg.window} consecutive valid scans for a window of "
            f"{mcfg.window} (longest: {longest} with {store.sequence(longest).num_scans} scans)"
        )
    val_specs = validation_windows(store, tcfg.val_sequences, mcfg.window, tcfg.val_windows)
    if tcfg.val_sequences and not val_specs:
        raise StoreError(
            f"validation sequences {', '.join(tcfg.val_sequences)} are shorter than a window of {mcfg.window}"
        )

    run_dir = Path(run_dir)
    ckpt_dir = run_dir / "checkpoints"
    last = ckpt_dir / "last.pt"
    resolved = config.model_dump(mode="json")
    if resume:
        if not last.is_file():
            raise HaposeError(f"{run_dir} has no checkpoints/last.pt to resume from; start it without --resume")
    elif last.is_file():
        raise HaposeError(f"{run_dir} already holds a run; pass --resume to continue it or choose a new RUN_DIR")

    device = resolve_device(tcfg.device)
    # Every rank has checked the run folder when they have all joined: only then does rank 0 write.
    ranks = distributed.start(device)
    main = ranks.is_main
    if main:
        ckpt_dir.mkdir(parents=True, exist_ok=True)
    start_state = None
    if resume:
        start_state = read_checkpoint(last, device)
        _check_resumable(start_state, last, resolved, store, store_location, set_options)
    start_step = start_state.step if start_state else 0
    if main:
        (run_dir / "config.yaml").write_text(_config_header(set_options) + dump_yaml(config))

    torch.manual_seed(tcfg.seed)
    model = HAPoseNet(mcfg).to(device)
    if ranks.rank:
        # the same initial weights on every rank, then a generator of its own (dropout)
        torch.manual_seed(tcfg.seed + ranks.rank)
    opt, sched = build_optimizer(model, tcfg)
    loader: DataLoader[Any] = DataLoader(
        cast("Dataset[Any]", ds),
        batch_size=share,
        sampler=distributed.StepSampler(start_step, tcfg.steps, tcfg.batch_size, ranks.rank, ranks.world_size),
        num_workers=tcfg.num_workers,
        persistent_workers=False,
        collate_fn=collate,
        prefetch_factor=4 if tcfg.num_workers else None,
    )
    # The other ranks only step (and share their RNG states with rank 0's checkpoints).
    with MetricsLog(run_dir / "metrics.jsonl") if main else contextlib.nullcontext() as log:
        # the log is None on the other ranks, which make none of the hooks that write it
        main_log = cast(MetricsLog, log)
        # Small CPU batches make the weights jitter from step to step (the predicted scale of a
        # window moved by a factor of 2 between checkpoints): validation and prediction use an average.
        ema = EMAHook(model, tcfg.ema_decay) if tcfg.ema_decay and main else None
        hooks, validation = [], None
        if main:
            metrics = MetricsHook(main_log, tcfg.log_every, tcfg.steps)
            hooks = [*([ema] if ema else []), metrics, ProgressHook(tcfg.steps, metrics, progress)]
        if tensorboard and main:
            hooks.append(TensorBoardHook(main_log, run_dir / "tensorboard"))
        if val_specs and main:
            val_ds = WindowDataset(str(store_location), list(tcfg.val_sequences), mcfg, seed=tcfg.seed + 1,
                                   specs=val_specs, storage_options=storage_options)
            guesses = blind_guesses(mean_motion([store.sequence(s).poses_velo for s in train_seqs]), mcfg.window)
            validation = ValidationHook(val_ds, guesses, ema.module if ema else model, main_log, every=tcfg.val_every,
                                        last_step=tcfg.steps, batch_size=tcfg.batch_size, device=device)
            hooks.append(validation)
        # The training store's preprocessing and channels: predict refuses a store of another.
        record = {"hapose_version": hapose.__version__, "config": resolved, "store_fingerprint": store.fingerprint,
                  "preprocess_config": store.attrs["preprocess_config"], "channels": store.channels,
                  "set_options": list(set_options)}
        hooks.append(CheckpointHook(ckpt_dir, record, every=tcfg.checkpoint_every, last_step=tcfg.steps,
                                    write=main))
        trainer = Trainer(model, opt, sched, raise_worker_failures(loader), loss=tcfg.loss, device=device,
                          amp=tcfg.amp, grad_clip=tcfg.grad_clip, hooks=hooks, source=str(store_location),
                          ranks=ranks)
        if start_state is not None:
            trainer.load_state_dict(start_state.state)
            # a resumed run of another length: the schedule of the new length, from this step on
            restart_schedule(opt, sched)
        t_start = time.perf_counter()
        trainer.train()
    seconds = time.perf_counter() - t_start
    distributed.stop(ranks)
    done = trainer.step - start_step
    return TrainReport(
        run_dir,
        trainer.step,
        trainer.last.loss if trainer.last else float("nan"),
        seconds,
        done * tcfg.batch_size / seconds if seconds else 0.0,
        validation.last if validation is not None else None,
        ranks.rank,
        ranks.world_size,
    )
