"""Drives with revisits (``revisits=`` of the simulator), at the trajectory level: no meshes, no rays."""

from __future__ import annotations

import numpy as np
import pytest

from hapose.datasets import sim
from hapose.datasets.sim.revisits import Navigator
from hapose.eval.loops import gt_loops, loop_segments

# Seed 39's sequence 00 holds two revisits in 1054 scans, the fewest of seeds 0-39.
SEED, FRAMES, NEEDED = 39, 1100, 1054


@pytest.fixture(scope="module")
def drive() -> sim.Trajectory:
    return sim.sequence_trajectory(SEED, "00", FRAMES, revisits=2)[2]


def _yaw(T: np.ndarray) -> np.ndarray:
    return np.arctan2(T[..., 1, 0], T[..., 0, 0])


def _off_path(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """``(N,)`` distance (m) of each of ``points (N, 2)`` from the polyline ``path (M, 2)``."""
    a, b = path[:-1], path[1:]
    ab = b - a
    t = np.clip(np.einsum("nmk,mk->nm", points[:, None] - a, ab) / np.maximum((ab**2).sum(1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(points[:, None] - (a + t[..., None] * ab), axis=2).min(axis=1)


def test_two_revisits_come_back_once_the_same_way_and_once_the_other(drive):
    assert len(drive.revisits) == 2
    assert {r.direction for r in drive.revisits} == {"same", "opposite"}
    assert drive.revisit_frames == NEEDED
    pairs = gt_loops(drive.poses_velo)  # what the KITTI pose file gives: 300 scans apart, 5 m
    segments = loop_segments(pairs)
    xy = drive.T_world_velo[:, :2, 3]
    for r in drive.revisits:
        (a, b), (c, d) = r.scans, r.first_pass
        assert 0 < c < d <= a < b <= FRAMES
        assert a - (d - 1) >= sim.MIN_REVISIT_GAP_SCANS
        assert r.length >= sim.MIN_REVISIT_LENGTH
        back = pairs[(pairs[:, 1] >= a) & (pairs[:, 1] < b) & (pairs[:, 0] >= c) & (pairs[:, 0] < d)]
        assert np.unique(back[:, 1]).size >= 0.8 * (b - a), r  # most of the way back is a loop
        assert np.any((segments[:, 0] < b) & (segments[:, 1] >= a))
        yaw = _yaw(drive.T_world_velo)
        turn = np.abs(np.angle(np.exp(1j * (yaw[back[:, 1]] - yaw[back[:, 0]]))))
        # how far the way back runs from the first pass's line: the same lane, or the other one
        off = np.median(_off_path(xy[a:b], xy[c:d]))
        if r.direction == "same":
            assert np.degrees(np.median(turn)) < 5.0 and off < 0.1, (np.median(turn), off)
        else:  # right-hand traffic: the lane centres are 3-4.4 m apart
            assert np.degrees(np.median(turn)) > 175.0 and 2.9 < off < 4.5, (np.median(turn), off)


@pytest.mark.parametrize("seed, revisits", [(SEED, 2), (11, 1)])
def test_a_longer_drive_begins_as_a_shorter_one_and_the_frames_needed_are_exact(seed, revisits):
    """Its first scans do not depend on how many are asked for, so the scans the revisits need
    are the same number whatever the drive's length: one scan fewer holds one revisit fewer.
    (Seed 11 passes a junction it stops at twice: the stop belongs to one passage.)"""
    n = sim.sequence_trajectory(seed, "00", 100, revisits=revisits)[2].revisit_frames
    long = sim.sequence_trajectory(seed, "00", n + 400, revisits=revisits)[2]
    short = sim.sequence_trajectory(seed, "00", n - 1, revisits=revisits)[2]
    just = sim.sequence_trajectory(seed, "00", n, revisits=revisits)[2]
    assert short.revisit_frames == just.revisit_frames == long.revisit_frames == n
    assert len(long.revisits) == revisits
    assert short.revisits == long.revisits[:-1] and just.revisits == long.revisits
    np.testing.assert_array_equal(just.T_world_velo, long.T_world_velo[:n])
    np.testing.assert_array_equal(short.T_world_velo, long.T_world_velo[: n - 1])


def test_revisits_come_from_their_own_streams():
    """A drive with revisits is another drive than the same seed without (its own streams and
    city), and one revisit is not the first of two."""
    _, _, plain = sim.sequence_trajectory(SEED, "00", 300)
    _, _, one = sim.sequence_trajectory(SEED, "00", 300, revisits=1)
    assert not np.allclose(plain.T_world_velo[-1], one.T_world_velo[-1], atol=1.0)
    assert one.revisits == () and plain.revisit_frames == 0 and one.revisit_frames > 300


def test_directions_alternate_from_a_drawn_first():
    grid = sim.make_street_grid(np.random.default_rng(1), 400.0)
    firsts = set()
    for seed in range(8):
        nav = Navigator(grid, np.random.default_rng(seed), 5, gap_m=[0.0] * 5, min_length=0.0)
        assert all(a != b for a, b in zip(nav.directions[:-1], nav.directions[1:]))
        firsts.add(nav.directions[0])
    assert firsts == {"same", "opposite"}
    with pytest.raises(ValueError, match="2 revisits need as many gaps, got 1"):
        Navigator(grid, np.random.default_rng(0), 2, gap_m=[0.0], min_length=0.0)
