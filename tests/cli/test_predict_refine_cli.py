"""``hapose predict --loops`` refused without the refinement (exit 2, the exact line, before any
work), and the refinement's one-line summary, weak scans and loops included."""

from __future__ import annotations

from typer.testing import CliRunner

from hapose.cli.app import app
from hapose.cli.predict_cmd import refine_line

runner = CliRunner()


def test_loops_without_the_refinement_is_one_line(tmp_path):
    r = runner.invoke(app, ["predict", str(tmp_path / "none.zarr"), str(tmp_path / "out"), "--loops", "off"])
    assert r.exit_code == 2
    assert r.stderr == "error: --loops off sets the refinement's loop closure: give --refine icp too\n"
    assert not (tmp_path / "out").exists()
    r = runner.invoke(app, ["predict", str(tmp_path / "none.zarr"), str(tmp_path / "out"), "--refine", "icp",
                            "--loops", "maybe"])
    assert r.exit_code == 2 and r.stderr == "error: --loops 'maybe': expected on or off\n"


def test_the_refinement_line():
    refine = {"guesses_won": {"network": 398, "constant-velocity": 1, "identity": 2},
              "weak_scans": [340, 341, 342, 351],
              "loop_closure": {"loops": [{"scans": [3, 900]}] * 3, "candidates": 41}}
    assert refine_line(refine) == ("refined: steps from 398 network, 2 identity, 1 constant-velocity; 4 scans weakly "
                                   "registered: 340-342, 351; 3 loops closed of 41 candidates")
    refine.update(weak_scans=[], loop_closure=None)
    assert refine_line(refine) == ("refined: steps from 398 network, 2 identity, 1 constant-velocity; no scan weakly "
                                   "registered; loops off")
