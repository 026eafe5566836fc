"""``hapose preprocess`` and ``hapose inspect``."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from hapose.cli.common import handle_errors, human_bytes, setup_logging, storage_option_param, storage_options
from hapose.cli.drive_format import deprecated_format_option, drive_format_option, resolve_drive_format


@handle_errors
def preprocess(
    drive: Path = typer.Argument(
        ..., help="The drive: a KITTI odometry root (sequences/, poses/), a folder of .bin/.ply/.pcd scans, or a "
        "ROS bag (.bag, or a ROS 2 bag folder).",
    ),
    store: str = typer.Argument(..., help="Store to write: a directory or a URL (s3://BUCKET/PATH, any fsspec URL)."),
    sequences: str | None = typer.Option(
        None, "--sequences", "-s", help="KITTI: sequences, e.g. 00,07 or 00-10; default all."
    ),
    drive_format: str | None = drive_format_option(),
    format_deprecated: str | None = deprecated_format_option("-f"),
    name: str | None = typer.Option(
        None, "--name", help="folder, rosbag: the two-digit sequence name the drive is stored under (default 00)."
    ),
    topic: str | None = typer.Option(
        None, "--topic", help="rosbag: the PointCloud2 topic (needed when the bag has several)."
    ),
    timestamps: Path | None = typer.Option(
        None, "--timestamps", help="folder: one timestamp (s) per scan; default DRIVE/times.txt if present, else 10 Hz."
    ),
    gt: Path | None = typer.Option(
        None, "--gt", help="folder, rosbag: ground-truth poses, KITTI or TUM rows; default DRIVE/poses.txt if present."
    ),
    config: str = typer.Option(
        "fast", "--config", "-c",
        help="Preset name (fast, paper, sim) or YAML file. The default, fast, is the preset the bundled model was "
        "trained for: 'hapose predict' without --checkpoint needs it.",
    ),
    workers: int | None = typer.Option(None, "--workers", "-w", min=1, help="Local dask workers; default all cores."),
    scheduler: str | None = typer.Option(None, "--scheduler", help="Use an existing dask cluster, tcp://HOST:PORT."),
    overwrite: bool = typer.Option(
        False, "--overwrite", help="Rebuild the named sequences; a store of another config is replaced whole."
    ),
    skip_bad_scans: bool = typer.Option(
        False,
        "--skip-bad-scans",
        help="Record broken scans, and scans left with fewer than padding.min_points points, as missing "
        "instead of failing.",
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log what each stage does."),
    storage_option: list[str] | None = storage_option_param(),
) -> None:
    """Preprocess drives (KITTI, point cloud folders, ROS bags) into a chunked zarr store (resumable, parallel)."""
    from hapose.pipelines.preprocess import run_preprocess
    from hapose.preprocess.config import load_preprocess_config

    setup_logging(verbose)
    layout = resolve_drive_format(drive_format, format_deprecated)
    options_of_store = storage_options(storage_option)
    cfg = load_preprocess_config(config)
    options = {"format": layout, "name": name, "topic": topic, "timestamps": timestamps, "gt": gt}
    report = run_preprocess(
        drive,
        store,
        config=cfg,
        sequences=sequences,
        workers=workers,
        scheduler=scheduler,
        overwrite=overwrite,
        skip_bad_scans=skip_bad_scans,
        progress=not quiet,
        drive_options={k: v for k, v in options.items() if v is not None},
        storage_options=options_of_store,
    )
    for seq_name, info in report.sequences.items():
        typer.echo(f"sequence {seq_name}: {info['num_scans']} scans, {info['status']}")
    if report.scans_written:
        typer.echo(
            f"wrote {report.scans_written} scans to {store} in {report.seconds:.1f} s "
            f"({report.scans_per_second:.2f} scans/s, {report.workers} workers)"
        )
    else:
        typer.echo(f"nothing to do: {store} already holds every sequence asked")


def _config_line(cfg: dict) -> str:
    crop, vox, gnd, nrm, pad, st = (cfg[k] for k in ("crop", "voxel", "ground", "normals", "padding", "store"))
    parts = [
        f"crop {crop['min_range']}-{crop['max_range'] or 'inf'} m",
        f"kitti angle fix {'on' if cfg['correction']['kitti_vertical_angle'] else 'off'}",
        f"voxel {vox['size']} m" if vox["size"] else "no voxel",
        f"ground RANSAC {gnd['distance_threshold']} m" if gnd["enabled"] else "ground kept",
        f"normals r={nrm['radius']} m k={nrm['max_nn']}",
        f"P_max {pad['max_points']}",
        f"{st['codec']}-{st['level']}, {st['scans_per_shard']} scans/shard",
    ]
    return " | ".join(parts)


@handle_errors
def inspect(
    store: str = typer.Argument(..., help="Store directory or URL (s3://, http(s)://, any fsspec URL)."),
    verify: bool = typer.Option(False, "--verify", help="Read every chunk and check checksums and fingerprints."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    storage_option: list[str] | None = storage_option_param(),
) -> None:
    """Show a store's sequences, parameters and size; --verify checks every chunk.

    A sequence whose arrays do not all open is shown as DAMAGED, and the command exits 2 naming it.
    """
    from tqdm.auto import tqdm

    from hapose.store import PoseStore

    setup_logging()
    ps = PoseStore(store, storage_options=storage_options(storage_option))
    info = ps.summary()
    if as_json:
        typer.echo(json.dumps(info, indent=2))
    else:
        typer.echo(f"store     {info['location']} (schema {info['schema_version']}, hapose {info['hapose_version']})")
        typer.echo(f"channels  {' '.join(info['channels'])}")
        typer.echo(f"config    {_config_line(info['config'])}")
        if info["bytes_on_disk"] is None:
            typer.echo(f"size      unknown (an HTTP store cannot be listed), {human_bytes(info['bytes_uncompressed'])} "
                       "uncompressed")
        else:
            typer.echo(
                f"size      {human_bytes(info['bytes_on_disk'])} on disk, {human_bytes(info['bytes_uncompressed'])} "
                f"uncompressed, compression ratio {info['compression_ratio']:.2f}"
            )
        typer.echo("")
        typer.echo(f"{'sequence':<9}{'scans':>7}{'missing':>9}{'mean pts':>10}{'GT':>5}{'complete':>10}{'stored':>12}")
        for s in info["sequences"]:
            typer.echo(
                f"{s['name']:<9}{s['num_scans']:>7}{len(s['missing_frames']):>9}{s['mean_points']:>10.0f}"
                f"{'yes' if s['has_gt'] else 'no':>5}"
                f"{'DAMAGED' if s.get('damaged') else 'yes' if s['complete'] else 'NO':>10}"
                f"{human_bytes(s['bytes_stored']) if s['bytes_stored'] is not None else '-':>12}"
            )
        grounds = [s for s in info["sequences"] if s.get("max_ground_points")]
        if grounds:
            typer.echo("")
        for s in grounds:
            typer.echo(f"ground    {s['name']}: {s['mean_ground_points']:.0f} points a scan on average (at most "
                       f"{s['max_ground_points']}), kept for --refine icp")
        reasons = [(s["name"], f, why) for s in info["sequences"] for f, why in s.get("missing_reasons", {}).items()]
        if reasons:
            typer.echo("")
        for name, frame, why in reasons:
            typer.echo(f"missing   {name} frame {int(frame):06d}: {why}")
        sources = [s for s in info["sequences"] if s.get("source", "kitti-odometry") != "kitti-odometry"
                   or s.get("assumed")]
        if sources:
            typer.echo("")
        for s in sources:
            typer.echo(f"source    {s['name']}: {s['source']}")
            for what, how in s.get("assumed", {}).items():
                typer.echo(f"assumed   {s['name']} {what}: {how}")
    damaged = [s["damaged"] for s in info["sequences"] if s.get("damaged")]
    if damaged:
        from hapose.errors import IntegrityError

        raise IntegrityError(damaged[0])
    if verify:
        total = sum(s["num_scans"] for s in info["sequences"])
        with tqdm(total=total, unit="scan", desc="verify", disable=quiet) as bar:
            checked = ps.verify(progress=bar.update)
        typer.echo(
            f"verified: {sum(checked.values())} scans of {len(checked)} sequences match their "
            "checksums and fingerprints"
        )


@handle_errors(interrupted="interrupted: nothing was published; re-run the same command")
def publish(
    store: str = typer.Argument(..., help="A finished store: a directory, a .zip file or a URL."),
    destination: str = typer.Argument(
        ..., help="Where the copy goes: a new folder, an empty s3:// prefix, or a new .zip file."
    ),
    storage_option: list[str] | None = storage_option_param(),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
) -> None:
    """Copy a store's complete sequences to a folder, S3 or one .zip file, and verify the copy.

    The copy is checked scan by scan against the source's checksums and fingerprints before it
    takes the destination's name; incomplete sequences are left out.
    """
    from tqdm.auto import tqdm

    from hapose.store.publish import publish_store

    setup_logging()
    bars: list = []  # the bar starts with the first key copied, after every check of the arguments

    def progress(n: int) -> None:
        if not bars:
            bars.append(tqdm(unit="item", desc="publish (copy, then verify)", disable=quiet))
        bars[0].update(n)

    try:
        report = publish_store(store, destination, storage_options=storage_options(storage_option),
                               progress=progress)
    finally:
        for bar in bars:
            bar.close()
    if report.skipped:
        typer.echo(f"left out incomplete sequence{'s' if len(report.skipped) > 1 else ''} {', '.join(report.skipped)}")
    typer.echo(
        f"published sequence{'s' if len(report.sequences) > 1 else ''} {', '.join(report.sequences)} "
        f"({report.scans_verified} scans verified) to {destination}: {report.keys} keys, "
        f"{human_bytes(report.bytes)} in {report.seconds:.1f} s"
    )
