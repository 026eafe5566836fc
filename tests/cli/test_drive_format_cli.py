"""``--drive-format``, the drive layout option of ``preprocess``, ``map`` and ``render``, through
CliRunner: ``--format`` (and ``-f`` on ``preprocess``) still works there with one deprecation line
on stderr; the help shows ``--drive-format`` only and names every registered format."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from hapose.cli.app import app
from hapose.cli.drive_format import DRIVE_FORMAT_HELP

runner = CliRunner()

WARNING = "warning: --format is deprecated for the drive layout; use --drive-format\n"


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture
def not_a_folder_drive(tmp_path):
    """A folder without point clouds and the line each command prints for it as a folder drive."""
    drive = tmp_path / "drive"
    drive.mkdir()
    (drive / "notes.txt").write_text("hello\n")
    line = (f"error: {drive} holds no .bin, .ply or .pcd file; expected a folder of point clouds, one .bin, .ply or "
            ".pcd file a scan\n")
    return drive, line


def _commands(drive, tmp_path):
    poses = tmp_path / "poses"
    poses.mkdir(exist_ok=True)
    return {
        "preprocess": ["preprocess", drive, tmp_path / "store.zarr", "-q"],
        "map": ["map", drive, poses, "-s", "00", "-o", tmp_path / "map.ply", "-q"],
        "render": ["render", drive, "-s", "00", "--start", 0, "--out", tmp_path / "w.png"],
    }


@pytest.mark.parametrize("command", ["preprocess", "map", "render"])
def test_drive_format_and_its_deprecated_name(command, not_a_folder_drive, tmp_path):
    drive, line = not_a_folder_drive
    args = _commands(drive, tmp_path)[command]
    r = invoke(*args, "--drive-format", "folder")
    assert (r.exit_code, r.stderr) == (2, line)
    r = invoke(*args, "--format", "folder")
    assert (r.exit_code, r.stderr) == (2, WARNING + line)
    r = invoke(*args, "--format", "folder", "--drive-format", "kitti")
    assert (r.exit_code, r.stderr) == (
        2, WARNING + "error: --format folder and --drive-format kitti both name the drive layout; give "
        "--drive-format only\n"
    )
    assert not (tmp_path / "store.zarr").exists() and not (tmp_path / "map.ply").exists()


def test_preprocess_short_f_is_the_deprecated_format(not_a_folder_drive, tmp_path):
    drive, line = not_a_folder_drive
    r = invoke("preprocess", drive, tmp_path / "store.zarr", "-f", "folder", "-q")
    assert (r.exit_code, r.stderr) == (2, WARNING + line)


def test_an_unknown_drive_format_lists_the_registered_ones(not_a_folder_drive, tmp_path):
    drive, _ = not_a_folder_drive
    r = invoke("preprocess", drive, tmp_path / "store.zarr", "--drive-format", "las", "-q")
    assert (r.exit_code, r.stderr) == (2, "error: --drive-format 'las': expected one of kitti, folder, rosbag\n")


@pytest.mark.parametrize("command", ["preprocess", "map", "render"])
def test_the_help_shows_drive_format_only(command):
    r = runner.invoke(app, [command, "--help"], env={"COLUMNS": "200", "TERM": "dumb"})
    assert r.exit_code == 0
    assert "--drive-format" in r.stdout
    assert "--format" not in r.stdout.replace("--drive-format", "")


def test_the_help_names_every_registered_format():
    from hapose.datasets import FORMATS

    names = list(FORMATS)
    assert DRIVE_FORMAT_HELP.startswith(f"{', '.join(names[:-1])} or {names[-1]} (docs/drives.md)")
