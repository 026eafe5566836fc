"""``hapose report`` and ``hapose render``: the comparison table and the alignment figure."""

from __future__ import annotations

from pathlib import Path

import typer

from hapose.cli.common import handle_errors, setup_logging
from hapose.cli.drive_format import deprecated_format_option, drive_format_option, resolve_drive_format


@handle_errors
def report(
    eval_jsons: list[Path] = typer.Argument(..., help="One 'hapose evaluate --json' file per method, in row order."),
    names: list[str] | None = typer.Option(
        None, "--names", "-n", help="Row names, one per EVAL_JSON: repeat the option or separate with commas."),
    out: Path | None = typer.Option(None, "--out", "-o", help="Write report.md and report.png into this folder."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log what each stage does."),
) -> None:
    """Compare methods side by side per sequence (window APE, time per window), best per column marked."""
    from hapose.pipelines.report import run_report

    setup_logging(verbose)
    row_names = [n.strip() for spec in names for n in spec.split(",")] if names else None
    result = run_report(eval_jsons, row_names, out)
    typer.echo(result.markdown, nl=False)
    if result.markdown_path is not None:
        typer.echo(f"wrote {result.markdown_path} and {result.png_path}")


@handle_errors
def render(
    drive: Path = typer.Argument(
        ..., help="The drive: a KITTI odometry root, a folder of .bin/.ply/.pcd scans or a ROS bag (docs/drives.md); "
        "GT from its pose file when it has one."
    ),
    sequence: str = typer.Option(..., "--sequence", "-s", help="The sequence, e.g. 07."),
    start: int = typer.Option(..., "--start", help="Index of the window's first scan."),
    window: int = typer.Option(10, "--window", "-W", help="Scans in the window."),
    poses: list[str] | None = typer.Option(
        None, "--poses", "-p",
        help="NAME=DIR: a panel aligned with DIR's trajectory of the sequence (XX.txt, XX.tum, ... as "
        "'hapose evaluate' reads them), or with one pose file; repeat for more."),
    out: Path = typer.Option(..., "--out", "-o", help="The PNG to write."),
    max_range: float = typer.Option(40.0, "--max-range", help="Draw points up to this range (m)."),
    drive_format: str | None = drive_format_option(),
    format_deprecated: str | None = deprecated_format_option(),
    topic: str | None = typer.Option(None, "--topic", help="rosbag: the PointCloud2 topic (when it has several)."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log what each stage does."),
) -> None:
    """Draw one window's scans unaligned, aligned with each trajectory and with GT (top views, a colour per scan)."""
    from hapose.pipelines.render import run_render

    setup_logging(verbose)
    layout = resolve_drive_format(drive_format, format_deprecated)
    options = {k: v for k, v in {"format": layout, "topic": topic}.items() if v is not None}
    result = run_render(drive, sequence, start, out, window=window, poses=poses or [], max_range=max_range,
                        drive_options=options)
    for name, (t, r) in result.window_ape.items():
        typer.echo(f"{name}: window APE {t:.4f} m, {r:.5f} rad")
    typer.echo(f"wrote {result.path} ({len(result.panels)} panels: {'; '.join(result.panels)})")
