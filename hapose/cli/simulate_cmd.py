"""``hapose simulate``: write simulated drives in the KITTI odometry layout."""

from __future__ import annotations

from pathlib import Path

import typer

from hapose.cli.common import handle_errors, setup_logging


@handle_errors
def simulate(
    out_root: Path = typer.Argument(..., help="KITTI odometry root to write (sequences/ and poses/ go here)."),
    sequences: str = typer.Option("00", "--sequences", "-s", help="Sequences to simulate, e.g. 00,01 or 00-03."),
    frames: int = typer.Option(200, "--frames", "-n", help="Scans per sequence (10 Hz)."),
    seed: int = typer.Option(0, "--seed", help="Same seed, same bytes; each sequence gets its own scene and route."),
    revisits: int = typer.Option(
        0,
        "--revisits",
        help="Come back over a street already driven N times (each at least 300 scans after the first pass, "
        "the same and the opposite direction by turns); the scans are recorded in simulate/XX.json.",
    ),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace sequences that exist already."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log what each stage does."),
) -> None:
    """Simulate LiDAR drives through procedural streets (HDL-64E model, exact GT) as KITTI files."""
    from hapose.datasets.sim import simulate_drive

    setup_logging(verbose)
    results = simulate_drive(
        out_root, sequences, frames, seed, overwrite=overwrite, progress=not quiet, revisits=revisits
    )
    for r in results:
        typer.echo(
            f"sequence {r.name}: {r.num_frames} scans, {r.length_m:.0f} m driven, "
            f"{r.points_per_scan.mean():.0f} points/scan, {r.seconds:.1f} s "
            f"({r.num_frames / max(r.seconds, 1e-9):.1f} scans/s) -> {r.sequence_dir}"
        )
        for v in r.trajectory.revisits:
            typer.echo(
                f"  revisit ({v.direction} direction, {v.length:.0f} m): scans {v.scans[0]}-{v.scans[1] - 1}, "
                f"first pass {v.first_pass[0]}-{v.first_pass[1] - 1}"
            )
