"""hapose's APE and RPE equal evo's on a real pair: KITTI 00's GT against the published ORB-SLAM2
and S-PTAM estimates (``../shared/kitti_meta``, or ``HAPOSE_KITTI_META``; skipped when absent).

evo is a test dependency only; hapose never imports it.
"""

from __future__ import annotations

import copy
import os
from pathlib import Path

import numpy as np
import pytest

from hapose.eval import evaluate_sequence
from hapose.trajectories.kitti_format import read_kitti_poses
from hapose.trajectories.tum_format import read_tum_poses, write_tum_poses

REPO = Path(__file__).resolve().parents[2]
KITTI_META = Path(os.environ.get("HAPOSE_KITTI_META", REPO / "../shared/kitti_meta")).resolve()
GT = KITTI_META / "poses" / "00.txt"
RTOL = 1e-6

evo_metrics = pytest.importorskip("evo.core.metrics", reason="evo is not installed (pip install evo)")
from evo.core.metrics import APE, RPE, PoseRelation, StatisticsType, Unit  # noqa: E402
from evo.tools import file_interface  # noqa: E402

pytestmark = pytest.mark.skipif(
    not GT.is_file(), reason=f"KITTI metadata not found at {KITTI_META} (set HAPOSE_KITTI_META)"
)

STATS = {
    "rmse": StatisticsType.rmse,
    "mean": StatisticsType.mean,
    "median": StatisticsType.median,
    "max": StatisticsType.max,
}
RELATIONS = {"translation_m": PoseRelation.translation_part, "rotation_rad": PoseRelation.rotation_angle_rad}


def _evo_stats(metric, ref, est) -> dict[str, dict[str, float]]:
    out = {}
    for key, rel in RELATIONS.items():
        m = metric(rel)
        m.process_data((ref, est))
        out[key] = {name: float(m.get_statistic(s)) for name, s in STATS.items()}
    return out


def _evo(est_path: Path, gt_path: Path = GT, read=file_interface.read_kitti_poses_file) -> dict:
    ref = read(str(gt_path))
    est = read(str(est_path))
    anchored = copy.deepcopy(est)
    anchored.align_origin(ref)
    aligned = copy.deepcopy(est)
    r, t, _ = aligned.align(ref, correct_scale=False)
    return {
        "ape_anchored": _evo_stats(APE, ref, anchored),
        "ape_aligned": _evo_stats(APE, ref, aligned),
        "rpe": _evo_stats(lambda rel: RPE(rel, delta=1, delta_unit=Unit.frames, all_pairs=False), ref, est),
        "R_align": r,
        "t_align": t,
    }


@pytest.fixture(scope="module")
def gt() -> np.ndarray:
    return read_kitti_poses(GT)


@pytest.mark.parametrize("estimate", ["KITTI_00_ORB.txt", "KITTI_00_SPTAM.txt"])
def test_ape_and_rpe_equal_evo(gt, estimate):
    est_path = KITTI_META / "estimates" / estimate
    if not est_path.is_file():
        pytest.skip(f"{est_path} not found")
    ours = evaluate_sequence("00", gt, read_kitti_poses(est_path), protocol="sequence")
    theirs = _evo(est_path)
    assert ours.num_scans == 4541
    for part in ("ape_anchored", "ape_aligned", "rpe"):
        mine = getattr(ours, part)
        for key in RELATIONS:
            for stat, want in theirs[part][key].items():
                got = getattr(getattr(mine, key), stat)
                assert got == pytest.approx(want, rel=RTOL), f"{estimate} {part} {key} {stat}: {got} vs evo {want}"
    np.testing.assert_allclose(ours.T_align[:3, :3], theirs["R_align"], atol=1e-9)
    np.testing.assert_allclose(ours.T_align[:3, 3], theirs["t_align"], rtol=1e-6, atol=1e-6)


def test_tum_files_of_hapose_read_and_evaluate_in_evo_as_in_hapose(gt, tmp_path):
    """KITTI 00's GT and ORB-SLAM2's estimate written by hapose as TUM: evo reads the poses hapose
    reads (to 1e-9), and its APE and RPE on them are hapose's."""
    est_path = KITTI_META / "estimates" / "KITTI_00_ORB.txt"
    if not est_path.is_file():
        pytest.skip(f"{est_path} not found")
    times = np.arange(len(gt)) * 0.1036
    gt_tum = write_tum_poses(tmp_path / "gt" / "00.tum", times, gt)
    est_tum = write_tum_poses(tmp_path / "est" / "00.tum", times, read_kitti_poses(est_path))
    ours_gt, ours_est = read_tum_poses(gt_tum)[1], read_tum_poses(est_tum)[1]
    for path, ours in ((gt_tum, ours_gt), (est_tum, ours_est)):
        theirs = file_interface.read_tum_trajectory_file(str(path))
        np.testing.assert_allclose(np.asarray(theirs.poses_se3), ours, rtol=0, atol=1e-9)
        np.testing.assert_allclose(theirs.timestamps, times, rtol=0, atol=1e-9)
    ours = evaluate_sequence("00", ours_gt, ours_est, protocol="sequence")
    theirs = _evo(est_tum, gt_tum, file_interface.read_tum_trajectory_file)
    for part in ("ape_anchored", "ape_aligned", "rpe"):
        for key in RELATIONS:
            for stat, want in theirs[part][key].items():
                got = getattr(getattr(getattr(ours, part), key), stat)
                assert got == pytest.approx(want, rel=RTOL), f"TUM {part} {key} {stat}: {got} vs evo {want}"
