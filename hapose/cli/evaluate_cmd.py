"""``hapose evaluate``."""

from __future__ import annotations

from pathlib import Path

import typer

from hapose.cli.common import handle_errors, setup_logging


@handle_errors
def evaluate(
    gt_dir: Path = typer.Argument(
        ..., help="GT: a folder of KITTI pose files XX.txt, or a KITTI root holding poses/XX.txt."
    ),
    est_dir: Path = typer.Argument(..., help="Estimates: a folder of XX.txt (as 'hapose predict' writes)."),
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
    json_path: Path | None = typer.Option(None, "--json", help="Write the full report as JSON to this file."),
    plots: Path | None = typer.Option(None, "--plots", help="Write XX_top.png and XX_errors.png into this folder."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log what each stage does."),
) -> None:
    """Evaluate estimated trajectories against KITTI GT: window APE, whole-sequence APE/RPE, t_rel/r_rel."""
    from hapose.eval.report import render_table
    from hapose.pipelines.evaluate import run_evaluate

    setup_logging(verbose)
    report = run_evaluate(
        gt_dir,
        est_dir,
        sequences=sequences,
        protocol=protocol,
        window=window,
        num_windows=num_windows,
        json_path=json_path,
        plots_dir=plots,
    )
    typer.echo(render_table(report))
    for note in report.notes:
        typer.echo(f"note: {note}")
    if report.json_path:
        typer.echo(f"wrote {report.json_path}")
    if report.plot_paths:
        typer.echo(f"wrote {len(report.plot_paths)} plots to {plots}")
