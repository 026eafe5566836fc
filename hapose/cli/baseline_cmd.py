"""``hapose baseline``."""

from __future__ import annotations

from pathlib import Path

import typer

from hapose.cli.common import handle_errors, renamed_option, setup_logging

#: Nothing resumes a baseline run: the same command starts it over.
INTERRUPTED = ("interrupted: OUT_DIR may hold the sequences finished so far, without run.json; re-run the same "
               "command to run them all again")


@handle_errors(interrupted=INTERRUPTED)
def baseline(
    method: str = typer.Argument(..., help="open3d-multiway (the seed paper's comparison) or kiss-icp."),
    kitti_root: Path = typer.Argument(
        ..., metavar="DRIVE",
        help="The drive: a KITTI odometry root, a folder of .bin/.ply/.pcd scans or a ROS bag (docs/drives.md).",
    ),
    out_dir: Path = typer.Argument(
        ..., help="Folder for XX.txt (KITTI format; XX.tum with --pose-format tum) and run.json, as 'hapose predict' "
        "writes."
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
    scheduler: str | None = typer.Option(
        None, "--scheduler", help="open3d-multiway: run the pairs on an existing dask cluster, tcp://HOST:PORT."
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
    pose_format: str | None = typer.Option(
        None, "--pose-format", help="kitti (XX.txt; default) or tum (XX.tum, with times.txt's timestamps); the same "
        "poses."
    ),
    old_format: str | None = typer.Option(None, "--format", hidden=True, help="Deprecated: --pose-format."),
    drive_format: str | None = typer.Option(
        None, "--drive-format", help="kitti, folder or rosbag; default: told from the layout."
    ),
    name: str | None = typer.Option(None, "--name", help="folder, rosbag: the sequence name to write (default 00)."),
    topic: str | None = typer.Option(None, "--topic", help="rosbag: the PointCloud2 topic (when it has several)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log what each stage does."),
) -> None:
    """Run a classical baseline on a drive (KITTI, a folder of scans, a ROS bag); score it with 'hapose evaluate'."""
    from hapose.pipelines.baselines import run_baseline

    setup_logging(verbose)
    pose_format = renamed_option(pose_format, old_format, old="--format", new="--pose-format",
                                 what="the pose format", default="kitti")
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
        scheduler=scheduler,
        progress=not quiet,
        pose_format=pose_format,
        drive_options={k: v for k, v in {"format": drive_format, "name": name, "topic": topic}.items()
                       if v is not None},
    )
    for name, info in report.sequences.items():
        typer.echo(
            f"sequence {name}: {info['num_scans']} scans, {info['windows']} windows of {window}, "
            f"{info['seconds_per_window']:.2f} s/window -> {report.paths[name]}"
        )
    typer.echo(
        f"{method}: {report.scans} scans in {report.seconds:.1f} s ({report.scans_per_second:.1f} scans/s); "
        f"{out_dir / 'run.json'}"
    )
