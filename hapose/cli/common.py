"""What every command shares: the error boundary, logging set-up, formatting."""

from __future__ import annotations

import functools
import logging
import os
import sys

import typer

from hapose.errors import HaposeError

INTERRUPTED = "interrupted: re-run the same command to resume"


def handle_errors(fn=None, *, interrupted: str = INTERRUPTED):
    """Turn a :class:`HaposeError` into one red line on stderr and exit code 2, and Ctrl-C
    (``KeyboardInterrupt``) into the line ``interrupted`` and exit code 130 (128 + SIGINT, as a
    shell reports it).

    Anything else is a bug and keeps its traceback. Use bare (``@handle_errors``) or with the
    line a command prints when interrupted (``@handle_errors(interrupted="...")``).
    """
    if fn is None:
        return functools.partial(handle_errors, interrupted=interrupted)

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except HaposeError as exc:
            typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
            raise typer.Exit(code=2) from None
        except KeyboardInterrupt:
            # Interrupted while zarr's event loop thread ran a task, asyncio logs "Task was
            # destroyed but it is pending!" as the interpreter exits; that task is moot now.
            logging.getLogger("asyncio").setLevel(logging.CRITICAL)
            typer.secho(interrupted, fg=typer.colors.YELLOW, err=True)
            raise typer.Exit(code=130) from None

    return wrapper


def renamed_option(value, old_value, *, old: str, new: str, what: str, default=None):
    """The value of an option that was renamed: ``new``'s, else the deprecated ``old``'s (with a
    one-line warning on stderr), else ``default``.

    Raises:
        ConfigError: both were given.
    """
    from hapose.errors import ConfigError

    if old_value is None:
        return default if value is None else value
    typer.secho(f"warning: {old} is deprecated for {what}; use {new}", fg=typer.colors.YELLOW, err=True)
    if value is not None:
        raise ConfigError(f"{old} {old_value} and {new} {value} both name {what}; give {new} only")
    return old_value


def storage_option_param():
    """``--storage-option KEY=VALUE`` (repeatable), the same on every command that opens a store."""
    return typer.Option(
        None, "--storage-option", metavar="KEY=VALUE",
        help="An option of a URL store's filesystem: endpoint_url=http://HOST:PORT, anon=true, key=..., "
        "client_kwargs.region_name=eu-west-1 (dotted keys nest); repeatable. AWS_* environment variables "
        "work too (docs/scale-out.md).",
    )


def storage_options(items: list[str] | None) -> dict | None:
    """The ``--storage-option`` arguments as fsspec's keyword arguments; ``None`` when none are given.

    Raises:
        ConfigError: an item that is not KEY=VALUE.
    """
    from hapose.store.location import parse_storage_options

    return parse_storage_options(items) if items else None


def setup_logging(verbose: bool = False) -> None:
    level = logging.INFO if verbose else logging.WARNING
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr, force=True)
    # dask.distributed logs every scheduler and worker event at INFO, and sets its logger levels
    # from dask's config when first imported; only its problems matter here.
    if not verbose:
        os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "warning")
        # ... and where it is imported already (a library caller, tests), on its logger itself
        logging.getLogger("distributed").setLevel(logging.WARNING)


def human_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if abs(n) < 1024 or unit == "TiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.1f} TiB"
