"""The ``hapose`` command line."""

from __future__ import annotations

import typer

from hapose import __version__
from hapose.cli.baseline_cmd import baseline
from hapose.cli.config_cmd import config_app
from hapose.cli.evaluate_cmd import evaluate
from hapose.cli.map_cmd import map_
from hapose.cli.predict_cmd import predict
from hapose.cli.report_cmd import render, report
from hapose.cli.simulate_cmd import simulate
from hapose.cli.store_cmds import inspect, preprocess, publish
from hapose.cli.train_cmd import train

app = typer.Typer(
    name="hapose",
    help=(
        "Learned LiDAR ego-pose estimation over bundles of scans: data pipeline, training, prediction, evaluation, "
        "baselines."
    ),
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"hapose {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
) -> None:
    """hapose: hierarchical-attention LiDAR pose estimation."""


app.command("preprocess", epilog="Example: hapose preprocess /data/kitti store.zarr --sequences 00,07")(preprocess)
app.command("inspect", epilog="Example: hapose inspect store.zarr --verify")(inspect)
app.command("train", epilog="Example: hapose train store.zarr runs/cpu --val-sequences 07 --set train.lr=3e-4")(train)
app.command("predict", epilog="Example: hapose predict store.zarr out/ --refine icp")(predict)
app.command("evaluate", epilog="Example: hapose evaluate /data/kitti out/ --protocol all --json eval.json")(evaluate)
app.command("simulate", epilog="Example: hapose simulate data/sim --sequences 00-09 --frames 300 --seed 1")(simulate)
app.command("baseline", epilog="Example: hapose baseline kiss-icp /data/kitti runs/kiss --sequences 07")(baseline)
app.command("report", epilog="Example: hapose report a.json kiss.json --names hapose,kiss-icp -o runs/")(report)
app.command("render", epilog="Example: hapose render /data/kitti -s 07 --start 0 --poses kiss=kiss/ -o a.png")(render)
app.add_typer(config_app, name="config", epilog="Example: hapose config show cpu")
app.command("publish", epilog="Example: hapose publish store.zarr s3://team-bucket/kitti.zarr")(publish)
app.command("map", epilog="Example: hapose map /data/kitti out/ --sequence 07 --out map.ply")(map_)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
