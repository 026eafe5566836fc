"""``run_evaluate``: folder layouts, sequence selection, run.json timing, JSON and plots."""

from __future__ import annotations

import json

import numpy as np
import pytest
from drives import chain

from hapose.errors import ConfigError, DatasetNotFoundError, InvalidDatasetError, OutputError
from hapose.eval import evaluate_sequence
from hapose.pipelines.evaluate import run_evaluate, select_sequences
from hapose.trajectories import write_kitti_poses, write_tum_poses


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
        f"{est} holds no trajectory of sequence 07 (07.txt, 07.kitti, 07_poses_kitti.txt, 07.tum or "
        "07_poses_tum.txt); it holds sequences 00, 05, 09; ask for those with --sequences"
    )
    with pytest.raises(DatasetNotFoundError) as exc:
        select_sequences(root, est, "09")
    assert str(exc.value).startswith(f"{root}/poses holds no trajectory of sequence 09 (09.txt, ")
    assert str(exc.value).endswith("; it holds sequences 00, 05, 07; ask for those with --sequences")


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


def test_a_refined_runs_quality_is_plotted_along_the_drive(dirs, tmp_path):
    pytest.importorskip("matplotlib")
    from hapose.registration.quality import COLUMNS
    from hapose.trajectories import write_quality

    root, est = dirs
    n = 60
    quality = {c: np.zeros(n) for c in COLUMNS}
    quality.update(frame=np.arange(n), guess=np.array(["origin"] + ["network"] * 50 + ["identity"] * 9, dtype=object),
                   fitness=np.linspace(1.0, 0.4, n), weakest=np.linspace(0.3, 0.0, n),
                   weak=(np.arange(n) > 50).astype(int), loop=(np.arange(n) < 10).astype(int))
    write_quality(est / "00.quality.csv", quality)
    # a quality file in a folder whose run.json records no refinement of 00 is not that trajectory's
    run_evaluate(root, est, plots_dir=tmp_path / "none")
    assert "00_quality.png" not in [p.name for p in (tmp_path / "none").iterdir()]
    (est / "run.json").write_text(json.dumps({"sequences": {"00": {"refine": {"pairs": 59}}}}))
    report = run_evaluate(root, est, plots_dir=tmp_path / "plots")
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == [
        "00_errors.png", "00_quality.png", "00_top.png", "05_errors.png", "05_top.png"]
    assert str(tmp_path / "plots" / "00_quality.png") in report.plot_paths
    # a quality file without a column the plot draws is one line naming it
    del quality["loop"]
    write_quality(est / "00.quality.csv", quality)
    with pytest.raises(OutputError) as exc:
        run_evaluate(root, est, plots_dir=tmp_path / "plots")
    assert str(exc.value) == (f"{est / '00.quality.csv'} has no column loop; expected the columns hapose predict "
                              "--refine icp writes (frame, guess, fitness, weakest, weak, loop among them)")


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


def _assert_same_figures(a, b, path=""):
    """Two report dicts hold the same numbers to 1e-9 (file paths apart)."""
    if isinstance(a, dict):
        keys = set(a) - {"gt_path", "est_path", "gt_dir", "est_dir"}
        assert keys == set(b) - {"gt_path", "est_path", "gt_dir", "est_dir"}, path
        for k in keys:
            _assert_same_figures(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same_figures(x, y, f"{path}[{i}]")
    elif isinstance(a, float):
        assert a == pytest.approx(b, rel=1e-9, abs=1e-12), path
    else:
        assert a == b, path


def test_tum_files_evaluate_as_their_kitti_twins(tmp_path):
    """A drive written as TUM on both sides gives the numbers of the same poses in memory and of
    its KITTI twin (written at full precision: write_kitti_poses' 10 digits would differ at 1e-9)."""
    rng = np.random.default_rng(0)
    gt, est = chain(260, yaw_rad=0.015), chain(260, step_m=1.04, yaw_rad=0.016)
    est[:, :3, 3] += rng.normal(scale=0.03, size=(260, 3))
    times = np.arange(260) * 0.1036
    for side, poses in (("gt", gt), ("est", est)):
        write_tum_poses(tmp_path / "tum" / side / "00.tum", times, poses)
        (tmp_path / "kitti" / side).mkdir(parents=True)
        np.savetxt(tmp_path / "kitti" / side / "00.txt", poses[:, :3].reshape(-1, 12), fmt="%.17g")
    tum = run_evaluate(tmp_path / "tum" / "gt", tmp_path / "tum" / "est", protocol="all")
    kitti = run_evaluate(tmp_path / "kitti" / "gt", tmp_path / "kitti" / "est", protocol="all")
    memory = evaluate_sequence("00", gt, est, protocol="all")
    assert tum.sequences[0].est_path == str(tmp_path / "tum" / "est" / "00.tum")
    assert tum.sequences[0].kitti is not None and tum.sequences[0].windows.count == 100  # every part compared
    _assert_same_figures(tum.to_dict(), kitti.to_dict())
    _assert_same_figures(tum.sequences[0].to_dict(), memory.to_dict())


def test_tum_gt_against_kitti_estimate_and_the_format_preference(tmp_path):
    """kiss-icp writes both formats into one folder; auto reads KITTI, --format tum the TUM file."""
    times = np.arange(60) * 0.1
    write_tum_poses(tmp_path / "gt" / "05_poses_tum.txt", times, chain(60, yaw_rad=0.02))
    write_kitti_poses(tmp_path / "est" / "05_poses_kitti.txt", chain(60, step_m=1.05, yaw_rad=0.02))
    write_tum_poses(tmp_path / "est" / "05_poses_tum.txt", times, chain(60, step_m=1.10, yaw_rad=0.02))
    auto = run_evaluate(tmp_path / "gt", tmp_path / "est")
    tum = run_evaluate(tmp_path / "gt", tmp_path / "est", pose_format="tum")
    assert auto.sequences[0].est_path.endswith("05_poses_kitti.txt")
    assert tum.sequences[0].est_path.endswith("05_poses_tum.txt")
    assert auto.sequences[0].gt_path == tum.sequences[0].gt_path == str(tmp_path / "gt" / "05_poses_tum.txt")
    # drift of 5 % and 10 % per metre: the windows' mean translation error doubles
    ratio = tum.summary()["mean_translation_m"] / auto.summary()["mean_translation_m"]
    assert ratio == pytest.approx(2.0, rel=1e-3)
    with pytest.raises(ConfigError) as exc:
        run_evaluate(tmp_path / "gt", tmp_path / "est", pose_format="csv")
    assert str(exc.value) == "--pose-format 'csv': expected auto, kitti or tum"


def test_tum_timestamps_must_agree(tmp_path):
    times = np.arange(40) * 0.1
    gt_path = write_tum_poses(tmp_path / "gt" / "00.tum", times, chain(40))
    gt_path.write_text("# hapose\n" + gt_path.read_text())
    shifted = times.copy()
    shifted[17:] += 0.0009  # within 1 ms: the same scans
    write_tum_poses(tmp_path / "est" / "00.tum", shifted, chain(40))
    assert run_evaluate(tmp_path / "gt", tmp_path / "est").sequences[0].num_scans == 40
    shifted[23:] += 0.0011
    est_path = write_tum_poses(tmp_path / "est" / "00.tum", shifted, chain(40))
    with pytest.raises(InvalidDatasetError) as exc:
        run_evaluate(tmp_path / "gt", tmp_path / "est")
    assert str(exc.value) == (
        f"{est_path}:24 is at 2.302000 s but {gt_path}:25 at 2.300000 s; poses are paired line by line, so their "
        "timestamps must agree to 1 ms"
    )
