"""``hapose simulate`` through Typer's CliRunner: determinism, exit codes and exact error lines."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from hapose.cli.app import app
from hapose.datasets.sim import BeamModel

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def digests(root):
    """File path (relative) -> sha256 of every file under ``root``."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def test_help_lists_simulate():
    r = invoke("--help")
    assert r.exit_code == 0
    assert "simulate" in r.output


def test_same_seed_same_bytes_other_seed_other_drive(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    for root, seed in ((a, 5), (b, 5), (c, 6)):
        r = invoke("simulate", root, "--sequences", "00,01", "--frames", 3, "--seed", seed, "--quiet")
        assert r.exit_code == 0, r.output
    lines = r.stdout.splitlines()
    assert len(lines) == 2
    assert lines[0].startswith("sequence 00: 3 scans, ") and lines[1].startswith("sequence 01: 3 scans, ")
    assert "points/scan" in lines[0] and "scans/s" in lines[0]

    da, db, dc = digests(a), digests(b), digests(c)
    assert "sequences/00/velodyne/000002.bin" in da and "poses/01.txt" in da
    assert da == db  # byte-identical
    assert set(dc) == set(da)
    for name in ("sequences/00/velodyne/000000.bin", "sequences/01/velodyne/000002.bin", "poses/00.txt"):
        assert dc[name] != da[name], name
    assert da["sequences/00/velodyne/000000.bin"] != da["sequences/01/velodyne/000000.bin"]


def test_progress_bar_counts_scans(tmp_path):
    r = invoke("simulate", tmp_path / "k", "--frames", 2)
    assert r.exit_code == 0
    assert "simulate" in r.stderr and "2/2" in r.stderr and "scan/s" in r.stderr


@pytest.mark.parametrize(
    "args, line",
    [
        (
            ("--frames", "0"),
            "error: frames = 0: a drive needs at least one scan; ask for a positive number of scans (--frames)",
        ),
        (
            ("--frames", "-3"),
            "error: frames = -3: a drive needs at least one scan; ask for a positive number of scans (--frames)",
        ),
        (("--seed", "-1"), "error: seed = -1: seeds are non-negative integers; give one such as 0 (--seed)"),
        (
            ("--sequences", "00,x"),
            "error: sequence selection '00,x': 'x' is not a sequence number or range; use a list and ranges "
            "of KITTI sequence numbers such as 00,07 or 00-10",
        ),
        ((("--sequences", " ")), "error: no sequence given; name sequences such as 00,01 or 00-03"),
        (
            ("--revisits", "-1"),
            "error: revisits = -1: the number of revisits is a non-negative integer; give 0 for none (--revisits)",
        ),
        (
            ("--frames", "1000", "--seed", "39", "--revisits", "2"),
            "error: --revisits 2 needs at least 1054 frames for sequence 00 with seed 39, not 1000: each revisit "
            "comes 300 or more scans after the first pass over its street; ask for --frames 1054 or more, or "
            "fewer revisits",
        ),
        (
            ("--sequences", "00,01", "--frames", "1054", "--seed", "39", "--revisits", "2"),
            "error: --revisits 2 needs at least 1334 frames for sequence 01 with seed 39, not 1054: each revisit "
            "comes 300 or more scans after the first pass over its street; ask for --frames 1334 or more, or "
            "fewer revisits",
        ),
    ],
)
def test_bad_options_are_one_line_and_exit_2(tmp_path, args, line):
    root = tmp_path / "k"
    r = invoke("simulate", root, *args, "--quiet")
    assert r.exit_code == 2
    assert r.stderr == line + "\n"
    assert not root.exists()  # validation runs before anything is written


def test_out_root_that_is_a_file_is_refused(tmp_path):
    f = tmp_path / "file.txt"
    f.write_text("x")
    r = invoke("simulate", f, "--frames", 2, "--quiet")
    assert r.exit_code == 2
    assert r.stderr == f"error: {f} is a file; OUT_ROOT must be a folder to hold sequences/ and poses/\n"


def test_existing_sequence_needs_overwrite(tmp_path):
    root = tmp_path / "k"
    assert invoke("simulate", root, "--frames", 2, "--quiet").exit_code == 0
    before = digests(root)
    r = invoke("simulate", root, "--frames", 3, "--seed", 1, "--quiet")
    assert r.exit_code == 2
    assert r.stderr == (
        f"error: {root}/sequences/00 exists already; choose another OUT_ROOT or sequence, "
        "or pass --overwrite to replace it\n"
    )
    assert digests(root) == before
    r = invoke("simulate", root, "--frames", 3, "--seed", 1, "--overwrite", "--quiet")
    assert r.exit_code == 0, r.output
    assert len(list((root / "sequences" / "00" / "velodyne").glob("*.bin"))) == 3
    assert len((root / "poses" / "00.txt").read_text().splitlines()) == 3


def test_revisits_are_driven_and_recorded(tmp_path, monkeypatch):
    """``--revisits 1`` on seed 39 (one revisit in 664 scans): the drive comes back, the record says
    where, and the GT poses written hold the loop there. A 3-beam, 60-step LiDAR keeps it quick."""
    from hapose.datasets.kitti import open_kitti
    from hapose.datasets.sim import drive
    from hapose.eval.loops import gt_loops

    monkeypatch.setattr(drive, "BeamModel", lambda: BeamModel(elevations_deg=(0.0, -10.0, -20.0), num_azimuth=60))
    root = tmp_path / "k"
    r = invoke("simulate", root, "--frames", 664, "--seed", 39, "--revisits", 1, "--quiet")
    assert r.exit_code == 0, r.output
    record = json.loads((root / "simulate" / "00.json").read_text())
    (rev,) = record["revisits"]
    assert rev["direction"] == "same" and rev["scans"][1] == 663 and rev["length_m"] >= 100.0
    (a, b), (c, d) = rev["scans"], rev["first_pass_scans"]
    assert a - (d - 1) >= 300
    assert r.stdout.splitlines()[1] == (
        f"  revisit (same direction, {rev['length_m']:.0f} m): scans {a}-{b - 1}, first pass {c}-{d - 1}"
    )
    (seq,) = open_kitti(root, "00")
    pairs = gt_loops(seq.poses_velo)
    back = pairs[(pairs[:, 1] >= a) & (pairs[:, 1] < b) & (pairs[:, 0] >= c) & (pairs[:, 0] < d)]
    assert np.unique(back[:, 1]).size >= 0.8 * (b - a)
