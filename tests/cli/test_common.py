"""The CLI's one error boundary: a HaposeError is one line and exit 2, Ctrl-C one line and exit 130."""

from __future__ import annotations

import pytest
import typer
from typer.testing import CliRunner

from hapose.cli.common import handle_errors
from hapose.errors import InvalidDatasetError

runner = CliRunner()


def _app(body, **kwargs) -> typer.Typer:
    app = typer.Typer()
    decorate = handle_errors(**kwargs) if kwargs else handle_errors
    app.command()(decorate(body))
    return app


def _interrupted() -> None:
    raise KeyboardInterrupt


def _bad_input() -> None:
    raise InvalidDatasetError("x.txt:3 is not a number")


def test_ctrl_c_is_one_line_and_exit_130():
    r = runner.invoke(_app(_interrupted), [], catch_exceptions=False)
    assert r.exit_code == 130
    assert r.stderr == "interrupted: re-run the same command to resume\n"
    assert r.stdout == ""


def test_a_command_names_its_own_way_to_resume():
    r = runner.invoke(_app(_interrupted, interrupted="interrupted: add --resume"), [], catch_exceptions=False)
    assert (r.exit_code, r.stderr) == (130, "interrupted: add --resume\n")


def test_hapose_errors_stay_one_line_and_exit_2_and_bugs_keep_their_traceback():
    r = runner.invoke(_app(_bad_input), [], catch_exceptions=False)
    assert (r.exit_code, r.stderr) == (2, "error: x.txt:3 is not a number\n")

    def bug() -> None:
        raise ZeroDivisionError("a bug")

    with pytest.raises(ZeroDivisionError):
        runner.invoke(_app(bug), [], catch_exceptions=False)


def test_every_command_is_behind_the_boundary():
    from hapose.cli.app import app

    for command in app.registered_commands:
        assert getattr(command.callback, "__wrapped__", None) is not None, command.name


def test_train_says_to_resume_with_resume(monkeypatch, tmp_path):
    import hapose.pipelines.train as train_pipeline
    from hapose.cli.app import app

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(train_pipeline, "run_train", interrupted)
    r = runner.invoke(app, ["train", str(tmp_path / "s.zarr"), str(tmp_path / "run")], catch_exceptions=False)
    assert r.exit_code == 130
    assert r.stderr == "interrupted: add --resume to the same command to continue from the last checkpoint\n"


def test_an_interrupted_prediction_or_baseline_says_it_starts_over(monkeypatch, tmp_path):
    import hapose.pipelines.baselines as baselines
    import hapose.pipelines.predict as predict
    from hapose.cli.app import app

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(predict, "run_predict", interrupted)
    monkeypatch.setattr(baselines, "run_baseline", interrupted)
    r = CliRunner().invoke(app, ["predict", str(tmp_path / "s.zarr"), str(tmp_path / "out")])
    assert (r.exit_code, r.stderr) == (130, "interrupted: OUT_DIR may hold the sequences finished so far, without "
                                            "run.json; re-run the same command to predict them all again\n")
    r = CliRunner().invoke(app, ["baseline", "kiss-icp", str(tmp_path), str(tmp_path / "out")])
    assert (r.exit_code, r.stderr) == (130, "interrupted: OUT_DIR may hold the sequences finished so far, without "
                                            "run.json; re-run the same command to run them all again\n")
