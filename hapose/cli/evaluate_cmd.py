"""``hapose evaluate``."""

from __future__ import annotations

from pathlib import Path

import typer

from hapose.cli.common import handle_errors, renamed_option, setup_logging


@handle_errors
def evaluate(
    gt_dir: Path = typer.Argument(
        ..., help="GT: a folder of trajectory files (KITTI XX.txt, XX.kitti, XX_poses_kitti.txt; TUM XX.tum, "
        "XX_poses_tum.txt), or a KITTI root holding poses/XX.txt."
    ),
    est_dir: Path = typer.Argument(
        ..., help="Estimates: a folder of trajectory files, named as for GT_DIR (as 'hapose predict' writes)."
    ),
    sequences: str | None = typer.Option(
        None, "--sequences", "-s", help="Sequences, e.g. 00,07 or 00-10; default all present in both."
    ),
    protocol: str = typer.Option(
        "windows", "--protocol", "-p", help="windows (the seed paper's), sequence (APE, RPE, KITTI t_rel/r_rel) or all."
    ),
    window: int = typer.Option(10, "--window", "-W", help="Scans per window (window protocol)."),
    num_windows: int = typer.Option(
        100, "--num-windows", "-K", help="Windows per sequence, spread evenly (fewer when short)."
    ),
    pose_format: str | None = typer.Option(
        None, "--pose-format",
        help="auto (default), kitti or tum: which file to read where a folder holds a sequence in both formats (as "
        "kiss-icp writes); auto reads KITTI.",
    ),
    old_format: str | None = typer.Option(None, "--format", hidden=True, help="Deprecated: --pose-format."),
    json_path: Path | None = typer.Option(
        None, "--json", help="Write the full report as JSON to this file; - writes it to stdout (the table to stderr)."
    ),
    plots: Path | None = typer.Option(
        None, "--plots",
        help="Write XX_top.png and XX_errors.png into this folder (and XX_quality.png for a refined run's "
        "XX.quality.csv).",
    ),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log what each stage does."),
) -> None:
    """Evaluate estimated trajectories against KITTI GT: window APE, whole-sequence APE/RPE, t_rel/r_rel."""
    from hapose.eval.report import render_table, report_json
    from hapose.pipelines.evaluate import run_evaluate

    setup_logging(verbose)
    pose_format = renamed_option(pose_format, old_format, old="--format", new="--pose-format",
                                 what="the pose format", default="auto")
    to_stdout = json_path is not None and str(json_path) == "-"
    report = run_evaluate(
        gt_dir,
        est_dir,
        sequences=sequences,
        protocol=protocol,
        window=window,
        num_windows=num_windows,
        json_path=None if to_stdout else json_path,
        plots_dir=plots,
        pose_format=pose_format,
    )
    # With --json - stdout holds the JSON alone (for a pipe into jq), the rest goes to stderr.
    typer.echo(render_table(report), err=to_stdout)
    for note in report.notes:
        typer.echo(f"note: {note}", err=to_stdout)
    if report.json_path:
        typer.echo(f"wrote {report.json_path}")
    if report.plot_paths:
        typer.echo(f"wrote {len(report.plot_paths)} plots to {plots}", err=to_stdout)
    if to_stdout:
        typer.echo(report_json(report), nl=False)
