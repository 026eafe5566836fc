"""``hapose predict``."""

from __future__ import annotations

from pathlib import Path

import typer

from hapose.cli.common import handle_errors, renamed_option, setup_logging, storage_option_param, storage_options

#: Nothing resumes a prediction: the same command starts it over.
INTERRUPTED = ("interrupted: OUT_DIR may hold the sequences finished so far, without run.json; re-run the same "
               "command to predict them all again")


def refine_line(refine: dict) -> str:
    """One line of what the refinement did: the guesses that won, the weak scans, the loops."""
    from hapose.registration.quality import ranges

    won = ", ".join(f"{n} {g}" for g, n in sorted(refine["guesses_won"].items(), key=lambda kv: -kv[1]))
    weak = refine["weak_scans"]
    weak_text = f"{len(weak)} scans weakly registered: {ranges(weak)}" if weak else "no scan weakly registered"
    lc = refine.get("loop_closure")
    loops = "loops off" if lc is None else (
        f"{len(lc['loops'])} loops closed of {lc['candidates']} candidates")
    return f"refined: steps from {won}; {weak_text}; {loops}"


@handle_errors(interrupted=INTERRUPTED)
def predict(
    store: str = typer.Argument(
        ..., help="Store written by 'hapose preprocess' (with its default preset for the bundled model): a folder "
        "or a URL (s3://, http(s)://)."
    ),
    out_dir: Path = typer.Argument(
        ..., help="Folder for XX.txt (KITTI format; XX.tum with --pose-format tum) and run.json."
    ),
    checkpoint: Path | None = typer.Option(
        None, "--checkpoint", "-c",
        help="Checkpoint written by 'hapose train' (e.g. RUN_DIR/checkpoints/last.pt); default the bundled model "
        "(docs/model_card.md).",
    ),
    sequences: str | None = typer.Option(
        None, "--sequences", "-s", help="Sequences, e.g. 00,07; default all complete."
    ),
    window: int | None = typer.Option(None, "--window", "-W", help="Scans per window (default: the training window)."),
    stride: int | None = typer.Option(None, "--stride", "-S", help="Scans between window starts (default W-1)."),
    batch_size: int | None = typer.Option(None, "--batch-size", "-b", min=1, help="Windows per forward pass "
                                          "(default 16)."),
    device: str | None = typer.Option(None, "--device", help="cpu, cuda or auto (default)."),
    stitch: str | None = typer.Option(
        None, "--stitch", help="chain (through shared scans; default) or graph (fuse overlaps)."
    ),
    passes: int | None = typer.Option(
        None, "--passes",
        help="Network passes a window, their poses averaged (default 1): odd ones mirror the scans left to right, "
        "each pair reads its own point sample; N times the network's time (docs/prediction.md: what they gain).",
    ),
    allow_config_mismatch: bool = typer.Option(
        False,
        "--allow-config-mismatch",
        help="Predict on a store preprocessed otherwise than the checkpoint's training store (a warning).",
    ),
    skip_bad_scans: bool = typer.Option(
        False, "--skip-bad-scans", help="Leave damaged scans out (interpolated, listed in run.json) instead of failing."
    ),
    refine: str | None = typer.Option(
        None, "--refine",
        help="none (the network alone; default) or icp (point-to-plane ICP between nearby scans from the network's "
        "poses, then one pose graph over the drive).",
    ),
    loops: str | None = typer.Option(
        None, "--loops",
        help="on (default with --refine icp) or off: close the drive's loops, revisits found by position and "
        "verified on local maps, as robust edges of the pose graph.",
    ),
    config: Path | None = typer.Option(
        None, "--config",
        help="YAML with a predict: section (window, stride, batch_size, device, stitch, seed, passes, and refine: "
        "with the refinement's keys); the options above override it (docs/prediction.md).",
    ),
    set_options: list[str] | None = typer.Option(
        None, "--set", metavar="KEY=VALUE",
        help="One key of the predict section over --config and the options, dotted, the value in YAML "
        "(refine.max_distance=0.8, refine.offsets=[1,2,4]; a refine key turns the refinement on); repeatable.",
    ),
    pose_format: str | None = typer.Option(
        None, "--pose-format", help="kitti (XX.txt; default) or tum (XX.tum, with the scans' timestamps); the same "
        "poses."
    ),
    old_format: str | None = typer.Option(None, "--format", hidden=True, help="Deprecated: --pose-format."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    storage_option: list[str] | None = storage_option_param(),
) -> None:
    """Predict whole-drive trajectories (KITTI or TUM files) from a store (with the bundled model, or --checkpoint)."""
    from hapose.datasets.kitti import parse_sequences
    from hapose.pipelines.predict import predict_config, run_predict

    setup_logging()
    options_of_store = storage_options(storage_option)
    pose_format = renamed_option(pose_format, old_format, old="--format", new="--pose-format",
                                 what="the pose format", default="kitti")
    given = {"window": window, "stride": stride, "batch_size": batch_size, "device": device, "stitch": stitch,
             "passes": passes}
    cfg = predict_config({k: v for k, v in given.items() if v is not None}, refine=refine, config_file=config,
                         set_options=[item.strip() for item in set_options or []], loops=loops)
    names = parse_sequences(sequences) if sequences is not None else None
    report = run_predict(
        store,
        checkpoint,
        out_dir,
        sequences=names,
        config=cfg,
        progress=not quiet,
        allow_config_mismatch=allow_config_mismatch,
        skip_bad_scans=skip_bad_scans,
        pose_format=pose_format,
        storage_options=options_of_store,
    )
    for name, info in report.sequences.items():
        typer.echo(
            f"sequence {name}: {info['num_scans']} scans in {info['windows']} windows, "
            f"{info['scans_per_second']:.1f} scans/s -> {report.paths[name]}"
        )
        if "refine" in info:
            typer.echo(f"  {refine_line(info['refine'])}")
    typer.echo(
        f"predicted {report.scans} scans in {report.seconds:.1f} s ({report.scans_per_second:.1f} scans/s); "
        f"{out_dir / 'run.json'}"
    )
