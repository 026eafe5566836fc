"""``hapose train``."""

from __future__ import annotations

import functools
import os
from pathlib import Path

import typer
from typer.core import TyperOption

from hapose.cli.common import handle_errors, setup_logging, storage_option_param, storage_options
from hapose.errors import HaposeError


def _one_line_per_run(fn):
    """Under torchrun, every rank runs the command: only the first rank to fail prints its error
    line, and the line of an interrupted run is printed once (by ``hapose train --nproc``'s own
    process, else by rank 0)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from hapose.pipelines.train import distributed

        try:
            return fn(*args, **kwargs)
        except HaposeError:
            if distributed.under_torchrun() and not distributed.claim_error_report():
                raise typer.Exit(code=2) from None
            raise
        except KeyboardInterrupt:
            if distributed.under_torchrun() and (os.environ.get(distributed.LAUNCHED_ENV) or os.environ["RANK"] != "0"):
                raise typer.Exit(code=130) from None
            raise

    return wrapper


def _command_line(ctx: typer.Context, leave_out: str) -> list[str]:
    """The command as it was given (its parsed parameters written back as arguments), without
    the parameter ``leave_out``: what ``--nproc`` starts in each process."""
    if ctx.info_name is None:  # click names every command it invokes; the process started needs it
        raise TypeError("the command has no name to start it again under torchrun")
    argv = [ctx.info_name]
    for param in ctx.command.params:
        value = ctx.params.get(param.name)
        if param.name == leave_out or value is None:
            continue
        if param.param_type_name == "argument":
            argv.append(str(value))
        elif isinstance(param, TyperOption) and param.is_flag:
            if value or param.secondary_opts:
                argv.append(param.opts[0] if value else param.secondary_opts[0])
        else:
            for item in value if param.multiple else [value]:
                argv += [param.opts[0], str(item)]
    return argv


@handle_errors(interrupted="interrupted: add --resume to the same command to continue from the last checkpoint")
@_one_line_per_run
def train(
    ctx: typer.Context,
    store: str = typer.Argument(..., help="Store written by 'hapose preprocess'."),
    run_dir: Path = typer.Argument(..., help="Run folder: config.yaml, metrics.jsonl, checkpoints/."),
    preset: str = typer.Option("cpu", "--preset", "-p", help="Training preset: cpu, cpu-paper or paper."),
    config: str | None = typer.Option(None, "--config", "-c", help="YAML with model:/train: keys over the preset."),
    set_options: list[str] | None = typer.Option(
        None, "--set", metavar="KEY=VALUE",
        help="One config key over the preset and --config, dotted, the value in YAML (train.lr=3e-4, "
        "model.attention.point_heads=2, train.augment.strides=[1,2]); repeatable.",
    ),
    steps: int | None = typer.Option(None, "--steps", min=1, help="Training steps (overrides the preset)."),
    val_sequences: str | None = typer.Option(None, "--val-sequences", help="Held-out sequences, e.g. 07 or 07,09."),
    resume: bool = typer.Option(False, "--resume", help="Continue RUN_DIR from its last checkpoint."),
    device: str | None = typer.Option(None, "--device", help="cpu or cuda (default: cuda when available)."),
    tensorboard: bool = typer.Option(
        False, "--tensorboard", help="Also write the metrics as TensorBoard events into RUN_DIR/tensorboard/."
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    storage_option: list[str] | None = storage_option_param(),
    nproc: int = typer.Option(
        1, "--nproc", min=1,
        help="Train in this many processes on this machine (torchrun, DDP: gloo on CPU, NCCL with a GPU each); "
        "they share train.batch_size.",
    ),
) -> None:
    """Train the hierarchical-attention pose network on a store."""
    from hapose.datasets.kitti import parse_sequences
    from hapose.errors import ConfigError
    from hapose.pipelines.train import load_run_config, run_train

    setup_logging()
    options_of_store = storage_options(storage_option)
    overrides: dict = {"train": {}}
    if steps is not None:
        overrides["train"]["steps"] = steps
    if val_sequences is not None:
        overrides["train"]["val_sequences"] = parse_sequences(val_sequences) or []
    if device is not None:
        if device not in ("cpu", "cuda"):
            raise ConfigError(f"--device {device!r}: expected cpu or cuda")
        overrides["train"]["device"] = device
    set_options = [item.strip() for item in set_options or []]
    cfg = load_run_config(preset, config, overrides, set_options=set_options)
    if nproc > 1:
        from hapose.pipelines.train import distributed

        if distributed.under_torchrun():
            raise ConfigError(f"--nproc {nproc} in a process that torchrun started; give torchrun --nproc_per_node")
        distributed.local_batch_size(cfg.train.batch_size, nproc)
        code = distributed.launch_local(nproc, _command_line(ctx, "nproc"))
        raise typer.Exit(code=code)
    report = run_train(store, run_dir, cfg, resume=resume, progress=not quiet, set_options=set_options,
                       tensorboard=tensorboard, storage_options=options_of_store)
    if report.rank:
        return  # rank 0 says what the run did
    typer.echo(
        f"trained {report.steps} steps in {report.seconds:.1f} s ({report.windows_per_second:.1f} windows/s), "
        f"final loss {report.final_loss:.4f}; checkpoint {run_dir / 'checkpoints' / 'last.pt'}"
    )
    v = report.last_validation
    if v is not None:
        g = v.all.guesses
        typer.echo(
            f"validation window APE: {v.all.model.ape_t:.3f} m, {v.all.model.ape_r:.4f} rad "
            f"over {v.all.windows} windows "
            f"(identity {g['identity'].ape_t:.3f} m / {g['identity'].ape_r:.4f} rad, "
            f"mean motion {g['mean_motion'].ape_t:.3f} m / {g['mean_motion'].ape_r:.4f} rad)"
        )
        turns = v.turning
        if turns.windows:
            typer.echo(
                f"  over the turning windows ({turns.windows} of {v.all.windows}): {turns.model.ape_t:.3f} m, "
                f"{turns.model.ape_r:.4f} rad (identity {turns.guesses['identity'].ape_t:.3f} m / "
                f"{turns.guesses['identity'].ape_r:.4f} rad)"
            )
