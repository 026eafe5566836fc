"""The ``hapose`` command line."""

from __future__ import annotations

import typer

from hapose import __version__
from hapose.cli.baseline_cmd import baseline
from hapose.cli.evaluate_cmd import evaluate
from hapose.cli.predict_cmd import predict
from hapose.cli.report_cmd import render, report
from hapose.cli.simulate_cmd import simulate
from hapose.cli.store_cmds import inspect, preprocess
from hapose.cli.train_cmd import train

app = typer.Typer(
    name="hapose",
    help=(
        "Learned LiDAR ego-pose estimation over bundles of scans: data pipeline, training, prediction, evaluation, "
        "baselines."
    ),
    no_args_is_help=True,
    add_completion=False,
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


app.command("preprocess")(preprocess)
app.command("inspect")(inspect)
app.command("train")(train)
app.command("predict")(predict)
app.command("evaluate")(evaluate)
app.command("simulate")(simulate)
app.command("baseline")(baseline)
app.command("report")(report)
app.command("render")(render)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
