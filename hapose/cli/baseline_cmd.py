"""``hapose baseline``."""

from __future__ import annotations

from pathlib import Path

import typer

from hapose.cli.common import handle_errors, setup_logging


@handle_errors
def baseline(
    method: str = typer.Argument(..., help="open3d-multiway (the seed paper's comparison) or kiss-icp."),
    kitti_root: Path = typer.Argument(..., help="KITTI odometry root holding sequences/XX/velodyne/*.bin."),
    out_dir: Path = typer.Argument(
        ..., help="Folder for XX.txt (KITTI format) and run.json, as 'hapose predict' writes."
    ),
    sequences: str | None = typer.Option(
        None, "--sequences", "-s", help="Sequences, e.g. 00,07 or 00-10; default all found."
    ),
    window: int = typer.Option(
        10, "--window", "-W", help="Scans per window (open3d-multiway's windows; the unit of time per window)."
    ),
    voxel_size: float | None = typer.Option(
        None, "--voxel-size", help="Voxel (m); default 0.05 for open3d-multiway, max_range/100 for kiss-icp."
    ),
    workers: int | None = typer.Option(
        None, "--workers", "-w", help="open3d-multiway: processes (default all cores); kiss-icp: threads."
    ),
    deskew: bool = typer.Option(
        False, "--deskew", help="kiss-icp: deskew each scan with per-point times from its azimuth."
    ),
    kitti_correction: bool | None = typer.Option(
        None,
        "--kitti-correction/--no-kitti-correction",
        help="KITTI's vertical-angle fix; default on for kiss-icp, off for open3d-multiway (as the seed paper ran it).",
    ),
    skip_bad_scans: bool = typer.Option(
        False, "--skip-bad-scans", help="Leave broken scans out and interpolate their poses."
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log what each stage does."),
) -> None:
    """Run a classical baseline on KITTI drives; score it with 'hapose evaluate KITTI_ROOT OUT_DIR'."""
    from hapose.pipelines.baselines import run_baseline

    setup_logging(verbose)
    report = run_baseline(
        method,
        kitti_root,
        out_dir,
        sequences=sequences,
        window=window,
        voxel_size=voxel_size,
        workers=workers,
        deskew=deskew,
        kitti_correction=kitti_correction,
        skip_bad_scans=skip_bad_scans,
        progress=not quiet,
    )
    for name, info in report.sequences.items():
        typer.echo(
            f"sequence {name}: {info['num_scans']} scans, {info['windows']} windows of {window}, "
            f"{info['seconds_per_window']:.2f} s/window -> {out_dir / (name + '.txt')}"
        )
    typer.echo(
        f"{method}: {report.scans} scans in {report.seconds:.1f} s ({report.scans_per_second:.1f} scans/s); "
        f"{out_dir / 'run.json'}"
    )
