"""``run_evaluate``: folder layouts, sequence selection, run.json timing, JSON and plots."""

from __future__ import annotations

import json

import pytest
from drives import chain

from hapose.errors import DatasetNotFoundError, InvalidDatasetError
from hapose.pipelines.evaluate import run_evaluate, select_sequences
from hapose.trajectories import write_kitti_poses


@pytest.fixture
def dirs(tmp_path):
    root, est = tmp_path / "kitti", tmp_path / "est"
    for name, n in (("00", 60), ("05", 40), ("07", 30)):
        write_kitti_poses(root / "poses" / f"{name}.txt", chain(n, yaw_rad=0.02))
    for name, n in (("00", 60), ("05", 40), ("09", 10)):
        write_kitti_poses(est / f"{name}.txt", chain(n, step_m=1.05, yaw_rad=0.021))
    return root, est


def test_kitti_root_and_flat_folder_give_the_same_pairs(dirs):
    root, est = dirs
    a = select_sequences(root, est)
    b = select_sequences(root / "poses", est)
    assert [n for n, _, _ in a] == ["00", "05"] == [n for n, _, _ in b]
    assert a[0][1] == root / "poses" / "00.txt" and a[0][2] == est / "00.txt"


def test_asked_sequence_missing_on_one_side(dirs):
    root, est = dirs
    with pytest.raises(DatasetNotFoundError) as exc:
        select_sequences(root, est, "00,07")
    assert str(exc.value) == (
        f"{est}/07.txt does not exist; {est} holds sequences 00, 05, 09; ask for those with --sequences"
    )
    with pytest.raises(
        DatasetNotFoundError, match=f"{root}/poses/09.txt does not exist; {root}/poses holds sequences 00, 05, 07"
    ):
        select_sequences(root, est, "09")


def test_run_evaluate_writes_json_and_plots(dirs, tmp_path):
    pytest.importorskip("matplotlib")
    root, est = dirs
    (est / "run.json").write_text(json.dumps({"sequences": {"00": {"seconds_per_window": 0.01}}}))
    out = tmp_path / "out" / "eval.json"
    report = run_evaluate(root, est, protocol="all", json_path=out, plots_dir=tmp_path / "plots")
    assert [s.name for s in report.sequences] == ["00", "05"]
    assert report.sequences[0].seconds_per_window == 0.01 and report.sequences[1].seconds_per_window is None
    d = json.loads(out.read_text())
    assert d["protocol"] == "all" and d["gt_dir"] == str(root / "poses")
    assert d["sequences"][1]["windows"]["count"] == 31
    assert [p.name for p in out.parent.iterdir()] == ["eval.json"]  # no temporary left behind
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == [
        "00_errors.png",
        "00_top.png",
        "05_errors.png",
        "05_top.png",
    ]


def test_bad_run_json_is_ignored(dirs):
    root, est = dirs
    (est / "run.json").write_text("{not json")
    report = run_evaluate(root, est, sequences="00")
    assert report.sequences[0].seconds_per_window is None


def test_nothing_is_written_when_an_input_is_bad(dirs, tmp_path):
    root, est = dirs
    write_kitti_poses(est / "05.txt", chain(39, yaw_rad=0.02))
    out = tmp_path / "eval.json"
    with pytest.raises(InvalidDatasetError):
        run_evaluate(root, est, json_path=out, plots_dir=tmp_path / "plots")
    assert not out.exists() and not (tmp_path / "plots").exists()


def test_method_and_parameters_come_from_run_json(dirs, tmp_path):
    root, est = dirs
    (est / "run.json").write_text(
        json.dumps(
            {
                "method": "open3d-multiway",
                "parameters": {"voxel_size": 0.5, "window": 10},
                "sequences": {"00": {"seconds_per_window": 12.5}, "05": {"seconds_per_window": 11.0}},
            }
        )
    )
    report = run_evaluate(root, est, json_path=tmp_path / "e.json")
    assert report.method == "open3d-multiway" and report.method_parameters == {"voxel_size": 0.5, "window": 10}
    d = json.loads((tmp_path / "e.json").read_text())
    assert d["method"] == "open3d-multiway" and d["method_parameters"]["voxel_size"] == 0.5
    assert [s["seconds_per_window"] for s in d["sequences"]] == [12.5, 11.0]
    (est / "run.json").unlink()
    d = run_evaluate(root, est).to_dict()
    assert d["method"] is None and d["method_parameters"] == {}
