"""Loops from GT poses (:mod:`hapose.eval.loops`), on hand-built drives with exact answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hapose.eval.loops import LoopScores, gt_loops, loop_precision_recall, loop_segments

LAP = 160  # scans a lap of the square: 40 m a side, 1 m a scan


def _poses(xy: np.ndarray) -> np.ndarray:
    """``(F, 4, 4)`` poses at ``xy (F, 2)`` (z = 0), each facing the next position."""
    d = np.diff(xy, axis=0, append=xy[-1:] + (xy[-1:] - xy[-2:-1]))
    yaw = np.arctan2(d[:, 1], d[:, 0])
    T = np.tile(np.eye(4), (xy.shape[0], 1, 1))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = np.cos(yaw), -np.sin(yaw), np.sin(yaw), np.cos(yaw)
    T[:, :2, 3] = xy
    return T


def _square_lap() -> np.ndarray:
    """``(160, 2)``: counter-clockwise round a 40 m square from (0, 0), 1 m a scan, whole metres."""
    k = np.arange(40.0)
    sides = [np.c_[k, 0 * k], np.c_[40 + 0 * k, k], np.c_[40 - k, 40 + 0 * k], np.c_[0 * k, 40 - k]]
    return np.concatenate(sides)


def test_a_square_driven_twice_the_same_way_loops_scan_for_scan():
    lap = _square_lap()
    poses = _poses(np.concatenate([lap, lap]))
    pairs = gt_loops(poses, min_separation=100, radius=0.5)  # 1 m apart on a lap: only the same point
    np.testing.assert_array_equal(pairs, np.c_[np.arange(LAP), np.arange(LAP) + LAP])
    assert pairs.dtype == np.int64
    assert gt_loops(poses, min_separation=LAP, radius=0.5).shape == (LAP, 2)  # j - i >= min_separation
    assert gt_loops(poses, min_separation=LAP + 1, radius=0.5).shape == (0, 2)
    np.testing.assert_array_equal(loop_segments(pairs), [[LAP, 2 * LAP - 1]])


def test_a_square_driven_back_the_other_way_loops_on_the_anti_diagonal():
    lap = _square_lap()
    back = lap[(LAP - np.arange(LAP)) % LAP]  # from (0, 0) clockwise
    poses = _poses(np.concatenate([lap, back]))
    pairs = gt_loops(poses, min_separation=100, radius=0.5)
    # (0, 160), then (i, 320 - i) while 320 - 2 i >= 100: i <= 110
    expected = np.r_[[[0, LAP]], np.c_[np.arange(1, 111), 2 * LAP - np.arange(1, 111)]]
    np.testing.assert_array_equal(pairs, expected)
    # later scans 160 and 210..319: the start of the second lap is a segment of its own
    np.testing.assert_array_equal(loop_segments(pairs), [[LAP, LAP], [2 * LAP - 110, 2 * LAP - 1]])


def test_three_laps_are_one_segment():
    lap = _square_lap()
    pairs = gt_loops(_poses(np.concatenate([lap, lap, lap])), min_separation=100, radius=0.5)
    assert pairs.shape == (3 * LAP, 2)  # lap 2 to lap 1, lap 3 to laps 1 and 2
    np.testing.assert_array_equal(loop_segments(pairs), [[LAP, 3 * LAP - 1]])


def test_a_straight_line_has_no_loop():
    poses = _poses(np.c_[np.arange(500.0), np.zeros(500)])
    assert gt_loops(poses).shape == (0, 2)
    assert loop_segments(gt_loops(poses)).shape == (0, 2)
    s = loop_precision_recall([[0, 400]], poses)
    assert s.precision == 0.0 and math.isnan(s.recall) and s.segments == 0


def test_radius_is_inclusive_and_three_dimensional():
    """A street driven back in the other lane, 3 m to the side: loops only at radius 3 m or more."""
    x = np.arange(100.0)
    poses = _poses(np.concatenate([np.c_[x, 0 * x], np.c_[x[::-1], 3 + 0 * x]]))
    pairs = gt_loops(poses, min_separation=100, radius=3.0)  # (i, 199 - i) while 199 - 2 i >= 100
    np.testing.assert_array_equal(pairs, np.c_[np.arange(50), 199 - np.arange(50)])
    assert gt_loops(poses, min_separation=100, radius=2.99).shape == (0, 2)
    poses[100:, 2, 3] = 1.0  # the second pass a metre higher: sqrt(10) apart
    assert gt_loops(poses, min_separation=100, radius=3.0).shape == (0, 2)
    assert gt_loops(poses, min_separation=100, radius=3.17).shape == (50, 2)


def _two_revisits() -> np.ndarray:
    """A 100 m street (scans 0-99), elsewhere, its first half again (400-449), elsewhere, its
    second half again (750-799): two revisit segments."""
    x = np.arange(100.0)
    away = np.arange(300.0)
    xy = np.concatenate(
        [
            np.c_[x, 0 * x],
            np.c_[away, 1000 + 0 * away],
            np.c_[x[:50], 0 * x[:50]],
            np.c_[away, 2000 + 0 * away],
            np.c_[x[50:], 0 * x[50:]],
        ]
    )
    return _poses(xy)


def test_segments_split_where_the_later_scans_break():
    poses = _two_revisits()
    pairs = gt_loops(poses, min_separation=300, radius=0.5)
    np.testing.assert_array_equal(pairs, np.r_[np.c_[np.arange(50), 400 + np.arange(50)],
                                                np.c_[50 + np.arange(50), 750 + np.arange(50)]])
    np.testing.assert_array_equal(loop_segments(pairs), [[400, 449], [750, 799]])
    gaps = np.array([[0, 10], [0, 11], [0, 12], [0, 30], [0, 31]])
    np.testing.assert_array_equal(loop_segments(gaps, segment_gap=10), [[10, 12], [30, 31]])
    np.testing.assert_array_equal(loop_segments(gaps, segment_gap=18), [[10, 31]])


def test_precision_counts_pairs_and_recall_counts_segments():
    poses = _two_revisits()
    kw = {"min_separation": 300, "radius": 0.5}
    # true, true (given backwards), a duplicate, 20 m off, and a pair too close in time
    found = [[10, 410], [420, 20], [10, 410], [10, 430], [0, 1]]
    s = loop_precision_recall(found, poses, **kw)
    assert s == LoopScores(precision=2 / 4, recall=1 / 2, true_pairs=2, found_pairs=4, found_segments=1, segments=2)
    s = loop_precision_recall([[10, 410], [60, 760]], poses, **kw)
    assert (s.precision, s.recall) == (1.0, 1.0)
    s = loop_precision_recall(np.zeros((0, 2)), poses, **kw)
    assert math.isnan(s.precision) and s.recall == 0.0 and s.segments == 2
    assert s.to_dict()["segments"] == 2


def test_tolerance_lets_a_pair_be_a_few_scans_off():
    poses = _two_revisits()
    kw = {"min_separation": 300, "radius": 0.5}
    off = [[10, 416]]  # 6 m from where scan 10 was, 3 scans off the loop (13, 413) in both scans
    assert loop_precision_recall(off, poses, **kw).true_pairs == 0
    s = loop_precision_recall(off, poses, tolerance_scans=3, **kw)
    assert (s.true_pairs, s.found_segments) == (1, 1)
    assert loop_precision_recall(off, poses, tolerance_scans=2, **kw).true_pairs == 0


def test_bad_input_names_the_rule():
    poses = _two_revisits()
    with pytest.raises(ValueError, match=r"poses must be \(F, 4, 4\) transforms, got shape \(800, 3\)"):
        gt_loops(poses[:, :3, 3])
    with pytest.raises(ValueError, match=r"found pairs must index the 800 poses \(0\.\.799\), got 0\.\.800"):
        loop_precision_recall([[0, 800]], poses)
    with pytest.raises(ValueError, match=r"found pairs must be \(N, 2\) scan indices, got shape \(3,\)"):
        loop_precision_recall([1, 2, 3], poses)
