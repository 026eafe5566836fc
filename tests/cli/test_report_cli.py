"""``hapose report`` through CliRunner, on reports written by ``hapose evaluate``."""

from __future__ import annotations

import json

import pytest
from drives import chain
from typer.testing import CliRunner

from hapose.cli.app import app
from hapose.trajectories import write_kitti_poses

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture
def evals(tmp_path):
    """Three methods' evaluations of one 40-scan GT: a good and a poor estimate with timings,
    and one whose run.json names no method."""
    gt = tmp_path / "gt"
    write_kitti_poses(gt / "00.txt", chain(40, yaw_rad=0.01))
    specs = {
        "good": (
            chain(40, step_m=1.01, yaw_rad=0.0101),
            {"method": "kiss-icp", "sequences": {"00": {"seconds_per_window": 0.4}}},
        ),
        "poor": (
            chain(40, step_m=1.05, yaw_rad=0.012),
            {"method": "open3d-multiway", "sequences": {"00": {"seconds_per_window": 90.0}}},
        ),
        "anon": (chain(40, step_m=1.02, yaw_rad=0.0100), None),
    }
    paths = []
    for name, (poses, run) in specs.items():
        est = tmp_path / name
        write_kitti_poses(est / "00.txt", poses)
        if run is not None:
            (est / "run.json").write_text(json.dumps(run))
        r = invoke("evaluate", gt, est, "--json", tmp_path / f"{name}.json")
        assert r.exit_code == 0, r.output
        paths.append(tmp_path / f"{name}.json")
    return paths


def test_report_markdown_and_png(evals, tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "report"
    r = invoke("report", *evals, "--out", out)
    assert r.exit_code == 0, r.output
    lines = r.stdout.splitlines()
    assert lines[2] == "| method | 00 t (m) | 00 r (rad) | 00 s/window |"
    t = {}
    for line in lines[4:7]:
        name, *cells = [c.strip() for c in line.strip("|").split("|")]
        t[name] = cells
    # Rows are named after run.json's method, else the estimates' folder. "good" drifts least in
    # translation and is fastest; "anon" turns exactly as the GT, so it is best in rotation; it
    # has no timing ("-").
    assert list(t) == ["kiss-icp", "open3d-multiway", "anon"]
    good, poor, anon = (json.loads(p.read_text())["sequences"][0]["windows"] for p in evals)
    assert good["mean_translation_m"] < anon["mean_translation_m"] < poor["mean_translation_m"]
    assert anon["mean_rotation_rad"] < good["mean_rotation_rad"] < poor["mean_rotation_rad"]
    assert t["kiss-icp"] == [f"**{good['mean_translation_m']:.4f}**", f"{good['mean_rotation_rad']:.5f}", "**0.400**"]
    assert t["open3d-multiway"] == [f"{poor['mean_translation_m']:.4f}", f"{poor['mean_rotation_rad']:.5f}", "90.00"]
    assert t["anon"] == [f"{anon['mean_translation_m']:.4f}", f"**{anon['mean_rotation_rad']:.5f}**", "-"]
    assert lines[-1] == f"wrote {out / 'report.md'} and {out / 'report.png'}"
    assert (out / "report.md").read_text() == "\n".join(lines[:-1]) + "\n"
    assert (out / "report.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_names_override(evals):
    r = invoke("report", *evals, "--names", "A,B", "--names", "C")
    assert r.exit_code == 0, r.output
    assert [line.split("|")[1].strip() for line in r.stdout.splitlines()[4:7]] == ["A", "B", "C"]


def test_names_count_must_match(evals):
    r = invoke("report", *evals, "--names", "A,B")
    assert r.exit_code == 2
    assert r.stderr == "error: --names gives 2 names for 3 evaluations; give one name per EVAL_JSON, in order\n"


def test_missing_and_bad_json(evals, tmp_path):
    r = invoke("report", evals[0], tmp_path / "none.json")
    assert (r.exit_code, r.stderr) == (
        2,
        f"error: {tmp_path / 'none.json'} does not exist; expected the JSON that `hapose evaluate --json` writes\n",
    )
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    r = invoke("report", bad)
    assert r.exit_code == 2
    assert r.stderr.startswith(f"error: {bad} is not valid JSON (") and r.stderr.count("\n") == 1
