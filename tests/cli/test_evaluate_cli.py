"""``hapose evaluate`` through CliRunner: the table, and one exact line with exit 2 for bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from drives import chain
from typer.testing import CliRunner

from hapose.cli.app import app
from hapose.trajectories import write_kitti_poses

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)




@pytest.fixture
def dirs(tmp_path):
    gt, est = tmp_path / "gt", tmp_path / "est"
    write_kitti_poses(gt / "00.txt", chain(150, yaw_rad=0.01))
    write_kitti_poses(est / "00.txt", chain(150, step_m=1.02, yaw_rad=0.011))
    return gt, est


def test_help_lists_evaluate():
    r = invoke("--help")
    assert r.exit_code == 0 and "evaluate" in r.output


def test_windows_table(dirs):
    gt, est = dirs
    r = invoke("evaluate", gt, est)
    assert r.exit_code == 0, r.output
    lines = r.stdout.splitlines()
    assert lines[1].split() == ["sequence", "scans", "windows", "APE", "t", "(m)", "APE", "r", "(rad)"]
    assert lines[3].split()[:3] == ["00", "150", "100"]
    assert "sequence protocol" not in r.stdout


def test_all_protocols_json_and_plots(dirs, tmp_path):
    pytest.importorskip("matplotlib")
    gt, est = dirs
    r = invoke("evaluate", gt, est, "--protocol", "all", "--json", tmp_path / "r.json", "--plots", tmp_path / "plots")
    assert r.exit_code == 0, r.output
    assert "t_rel (%)" in r.stdout
    assert f"wrote {tmp_path / 'r.json'}" in r.stdout
    assert f"wrote 2 plots to {tmp_path / 'plots'}" in r.stdout
    d = json.loads((tmp_path / "r.json").read_text())
    assert d["sequences"][0]["kitti"]["segments"] > 0


def test_window_longer_than_the_sequence_is_a_note(dirs):
    gt, est = dirs
    r = invoke("evaluate", gt, est, "--window", "200")
    assert r.exit_code == 0, r.output
    assert r.stdout.splitlines()[3].split() == ["00", "150", "0", "-", "-"]
    assert "note: sequence 00: 150 scans, fewer than one window of 200; no window evaluated" in r.stdout


def test_different_lengths(dirs):
    gt, est = dirs
    write_kitti_poses(est / "00.txt", chain(149, yaw_rad=0.01))
    r = invoke("evaluate", gt, est)
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {est}/00.txt has 149 poses but {gt}/00.txt has 150; an estimate needs one pose per GT scan "
        "(line i for scan i)\n"
    )


def test_malformed_line(dirs):
    gt, est = dirs
    lines = (est / "00.txt").read_text().splitlines()
    lines[6] = " ".join(lines[6].split()[:11])
    (est / "00.txt").write_text("\n".join(lines) + "\n")
    r = invoke("evaluate", gt, est)
    assert r.exit_code == 2
    assert r.stderr == f"error: {est}/00.txt:7 has 11 numbers; KITTI pose files must have 12 entries per row\n"


def test_non_rigid_matrix(dirs):
    gt, est = dirs
    poses = chain(150, yaw_rad=0.01)
    poses[41, :3, :3] *= 1.5
    write_kitti_poses(gt / "00.txt", poses)
    r = invoke("evaluate", gt, est)
    assert r.exit_code == 2
    assert r.stderr == f"error: {gt}/00.txt:42 is not a rigid transform (rotation not orthonormal)\n"


def test_unknown_protocol(dirs):
    gt, est = dirs
    r = invoke("evaluate", gt, est, "--protocol", "segments")
    assert r.exit_code == 2
    assert r.stderr == "error: protocol 'segments' is unknown; use one of windows, sequence, all\n"


def test_missing_dirs(dirs, tmp_path):
    gt, est = dirs
    r = invoke("evaluate", tmp_path / "nope", est)
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {tmp_path / 'nope'} does not exist or is not a folder; GT_DIR must be a folder of trajectory "
        "files (KITTI XX.txt, XX.kitti or XX_poses_kitti.txt, TUM XX.tum or XX_poses_tum.txt) or a KITTI root "
        "holding poses/XX.txt\n"
    )
    r = invoke("evaluate", gt, tmp_path / "none")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {tmp_path / 'none'} does not exist or is not a folder; EST_DIR must be a folder of trajectory "
        "files (KITTI XX.txt, XX.kitti or XX_poses_kitti.txt, TUM XX.tum or XX_poses_tum.txt), as `hapose predict` "
        "writes\n"
    )


def test_missing_sequence_lists_what_exists(dirs):
    gt, est = dirs
    r = invoke("evaluate", gt, est, "--sequences", "00,07")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {gt} holds no trajectory of sequence 07 (07.txt, 07.kitti, 07_poses_kitti.txt, 07.tum or "
        "07_poses_tum.txt); it holds sequences 00; ask for those with --sequences\n"
    )


def test_bad_sequence_selection(dirs):
    gt, est = dirs
    r = invoke("evaluate", gt, est, "--sequences", "x")
    assert r.exit_code == 2
    assert r.stderr.startswith("error: sequence selection 'x': 'x' is not a sequence number or range")
    assert r.stderr.count("\n") == 1


def test_trailing_blank_lines_in_estimate_and_gt(dirs):
    gt, est = dirs
    plain = invoke("evaluate", gt, est)
    for p in (gt / "00.txt", est / "00.txt"):
        p.write_text(p.read_text() + "\n\n")
    r = invoke("evaluate", gt, est)
    assert r.exit_code == 0, r.output
    assert r.stdout == plain.stdout


def test_json_to_stdout(dirs, tmp_path):
    gt, est = dirs
    plain = invoke("evaluate", gt, est, "--protocol", "all")
    r = invoke("evaluate", gt, est, "--protocol", "all", "--json", "-")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)  # stdout is the JSON alone
    assert d["protocol"] == "all" and d["sequences"][0]["name"] == "00" and d["sequences"][0]["num_scans"] == 150
    assert r.stderr == plain.stdout  # the table, on stderr
    assert not (tmp_path / "-").exists() and not any(p.name == "-" for p in tmp_path.iterdir())


def test_tum_estimates_and_a_bad_format(dirs, tmp_path):
    from hapose.trajectories import read_kitti_poses, write_tum_poses

    gt, est = dirs
    kitti = invoke("evaluate", gt, est, "--json", "-")
    tum = tmp_path / "tum"
    write_tum_poses(tum / "00.tum", np.arange(150) * 0.1, read_kitti_poses(est / "00.txt"))
    r = invoke("evaluate", gt, tum, "--json", "-")
    assert r.exit_code == 0, r.output
    a, b = json.loads(kitti.stdout)["sequences"][0], json.loads(r.stdout)["sequences"][0]
    assert b["est_path"] == str(tum / "00.tum")
    assert b["windows"]["count"] == 100 and b["windows"]["mean_translation_m"] > 0.01
    assert b["windows"]["mean_translation_m"] == pytest.approx(a["windows"]["mean_translation_m"], rel=1e-9)
    r = invoke("evaluate", gt, tum, "--pose-format", "csv")
    assert (r.exit_code, r.stderr) == (2, "error: --pose-format 'csv': expected auto, kitti or tum\n")
    r = invoke("evaluate", gt, tum, "--format", "csv")
    assert (r.exit_code, r.stderr) == (2, "warning: --format is deprecated for the pose format; use --pose-format\n"
                                          "error: --pose-format 'csv': expected auto, kitti or tum\n")
    (tum / "00.tum").rename(tum / "00.txt")
    r = invoke("evaluate", gt, tum)
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {tum / '00.txt'}:1 has 8 numbers; KITTI pose files must have 12 entries per row (this looks like "
        "a TUM file: name it 00.tum)\n"
    )
