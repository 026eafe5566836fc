"""Refinement on a synthetic street: ICP pairs and the pose graph together recover the known poses
from a perturbed start, and bad settings are refused. The parts alone: test_icp.py, test_pose_graph.py."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError
from street import drive, perturbed, pose_errors

from hapose.geometry import inverse
from hapose.registration.refine import RefineConfig, refine_trajectory


@pytest.fixture(scope="module")
def window():
    rng = np.random.default_rng(7)
    poses, scans = drive(10, rng)
    return poses, scans


@pytest.mark.parametrize("init", ["poses", "constant-velocity"])
def test_refinement_recovers_a_window_from_a_perturbed_start(window, init):
    poses, scans = window
    truth = np.einsum("ab,kbc->kac", inverse(poses[0]), poses)
    start = perturbed(truth, np.random.default_rng(1), 0.25, 0.01)
    assert pose_errors(start, truth)[0] > 0.5
    res = refine_trajectory(lambda k: scans[k], len(scans), start, RefineConfig(threads=2), init=init)
    t_err, r_err = pose_errors(res.poses_velo, truth)
    assert t_err < 0.05, t_err
    assert r_err < 0.002, r_err
    np.testing.assert_array_equal(res.poses_velo[0], np.eye(4))
    s = res.summary()
    # the default offsets 1, 2, 4 (and 10, 20 and 40, which a window of 10 scans does not reach)
    assert s["pairs"] == 9 + 8 + 6 and s["pairs_accepted"] == 23 and s["pairs_dropped"] == []


def test_long_pairs_start_at_every_few_scans_only():
    poses, scans = drive(45, np.random.default_rng(3), yaw=0.0)
    truth = np.einsum("ab,kbc->kac", inverse(poses[0]), poses)
    start = perturbed(truth, np.random.default_rng(2), 0.1, 0.005)
    res = refine_trajectory(lambda k: scans[k], len(scans), start, RefineConfig(offsets=(1, 8, 20), threads=2))
    pairs = sorted((p.i, p.j) for p in res.pairs)
    # 8 apart: at every 2nd scan (8 // 4); 20 apart: at every 5th
    assert pairs == sorted([(i, i + 1) for i in range(44)] + [(j - 8, j) for j in range(8, 45, 2)]
                           + [(j - 20, j) for j in range(20, 45, 5)])
    assert res.summary()["pairs_dropped"] == []
    assert pose_errors(start, truth)[0] > 2.0
    t_err, r_err = pose_errors(res.poses_velo, truth)
    assert t_err < 0.08 and r_err < 0.001, (t_err, r_err)
    # the long pairs hold the drift down: without them, 3x the error at the end of the 66 m
    short = refine_trajectory(lambda k: scans[k], len(scans), start, RefineConfig(offsets=(1, 2, 4), threads=2))
    assert pose_errors(short.poses_velo, truth)[0] > 2 * t_err
    every = refine_trajectory(lambda k: scans[k], len(scans), start,
                              RefineConfig(offsets=(1, 8, 20), pairs_spanning=0, threads=2))
    assert len(every.pairs) == 44 + 37 + 25


def test_refinement_keeps_the_guess_where_icp_fails(window):
    poses, scans = window
    truth = np.einsum("ab,kbc->kac", inverse(poses[0]), poses)
    blank = [s if k != 5 else s[:40] for k, s in enumerate(scans)]  # scan 5 has 40 points left
    res = refine_trajectory(lambda k: blank[k], len(blank), truth,
                            RefineConfig(threads=1, min_fitness=0.5, offsets=(1, 2, 5)))
    dropped = res.summary()["pairs_dropped"]
    # every pair with scan 5: (0, 5) matches most of its 40 points, above min_fitness, below min_correspondences
    # (with 5 points left, that pair's fitness went from 0 to 1 from run to run of the same process)
    assert dropped == [[4, 5], [5, 6], [3, 5], [0, 5], [5, 7]]
    far = next(p for p in res.pairs if (p.i, p.j) == (0, 5))
    assert far.fitness > 0.8 and far.correspondences < RefineConfig().min_correspondences
    # the graph stays connected through the kept guesses (here the truth) and the far pairs
    t_err, r_err = pose_errors(res.poses_velo, truth)
    assert t_err < 0.05 and r_err < 0.002


def test_refine_config_needs_the_consecutive_pairs():
    with pytest.raises(ValidationError, match="must include 1"):
        RefineConfig(offsets=(2, 3))
    assert RefineConfig(offsets=(3, 1, 1)).offsets == (1, 3)
