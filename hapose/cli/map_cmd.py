"""``hapose map``."""

from __future__ import annotations

from pathlib import Path

import typer

from hapose.cli.common import handle_errors, setup_logging
from hapose.cli.drive_format import deprecated_format_option, drive_format_option, resolve_drive_format


@handle_errors(interrupted="interrupted: no map written; re-run the same command")
def map_(
    drive: Path = typer.Argument(
        ..., help="The drive: a KITTI odometry root, a folder of .bin/.ply/.pcd scans or a ROS bag (docs/drives.md)."
    ),
    poses_dir: Path = typer.Argument(
        ..., help="The trajectory: a folder of KITTI pose files XX.txt ('hapose predict', a baseline's) or a KITTI "
        "root holding poses/XX.txt (GT)."
    ),
    sequence: str = typer.Option(..., "--sequence", "-s", help="The sequence, e.g. 07."),
    out: Path = typer.Option(
        ..., "--out", "-o", help="The map, .ply or .pcd; its trajectory goes to <stem>_trajectory.ply beside it."
    ),
    voxel: float = typer.Option(0.2, "--voxel", help="Voxel edge (m): each voxel becomes the mean of its points."),
    max_range: float = typer.Option(50.0, "--max-range", help="Drop points farther than this from their sensor (m)."),
    every: int = typer.Option(1, "--every", help="Use every Nth scan."),
    sharpness: bool = typer.Option(
        False, "--sharpness", help="Also print the map's mean point-to-plane spread (m; lower is sharper)."
    ),
    drive_format: str | None = drive_format_option(),
    format_deprecated: str | None = deprecated_format_option(),
    topic: str | None = typer.Option(None, "--topic", help="rosbag: the PointCloud2 topic (when it has several)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log what each stage does."),
) -> None:
    """Merge a drive's scans, moved by a trajectory, into one voxelised point-cloud map (PLY or PCD)."""
    from hapose.pipelines.map import run_map

    setup_logging(verbose)
    layout = resolve_drive_format(drive_format, format_deprecated)
    r = run_map(drive, poses_dir, sequence, out, voxel=voxel, max_range=max_range, every=every,
                sharpness=sharpness, progress=not quiet,
                drive_options={k: v for k, v in {"format": layout, "topic": topic}.items() if v is not None})
    typer.echo(
        f"sequence {r.sequence}: {r.scans} of {r.num_scans} scans, {r.points:,} points in {r.voxels:,} voxels of "
        f"{r.voxel:g} m, {r.seconds:.1f} s ({r.scans_per_second:.1f} scans/s) -> {r.path}, {r.trajectory_path}"
    )
    if r.sharpness is not None:
        typer.echo(f"sharpness: {r.sharpness:.4f} m mean point-to-plane spread (lower is sharper)")
