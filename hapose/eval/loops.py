"""Loops in a drive from its GT poses, and how well a set of found loops matches them.

A *loop* is a pair of scans ``(i, j)``, ``i < j``, at least ``min_separation`` scans apart, whose
GT positions lie within ``radius`` m of each other: the car is back where it was. Positions are
the translations of the poses, in whatever frame they share (KITTI's camera 0, the LiDAR's
first scan, a world frame): distances do not depend on it.

*Revisit segments* keep recall from counting pairs: a segment is a maximal run of later scans
``j`` that have a loop partner, where gaps of up to ``segment_gap`` scans do not break a run. A car that
drives 100 m of a street again is one segment, however many pairs that makes; a car that stands
at a place it passed before is one segment too. A drive that loops without a break (a square
driven three times over) is one segment for all its laps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _positions(poses: np.ndarray) -> np.ndarray:
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"poses must be (F, 4, 4) transforms, got shape {poses.shape}")
    return poses[:, :3, 3]


def gt_loops(poses: np.ndarray, *, min_separation: int = 300, radius: float = 5.0) -> np.ndarray:
    """The loops of a drive: every pair of scans ``min_separation`` or more apart whose GT positions
    lie within ``radius`` m (inclusive, 3-D distance).

    Args:
        poses: ``(F, 4, 4)`` GT poses ``T_world_i`` (any world frame; only the translations count).
        min_separation: fewest scans ``j - i`` between the two scans of a loop.
        radius: m.

    Returns:
        ``(K, 2)`` int64 pairs ``(i, j)``, ``i < j``, sorted by ``i`` then ``j``.
    """
    from scipy.spatial import cKDTree

    xyz = _positions(poses)
    if xyz.shape[0] < 2:
        return np.zeros((0, 2), dtype=np.int64)
    pairs = cKDTree(xyz).query_pairs(r=float(radius), output_type="ndarray").astype(np.int64)
    pairs = np.sort(pairs, axis=1)  # query_pairs gives i < j already; keep it true whatever it gives
    pairs = pairs[pairs[:, 1] - pairs[:, 0] >= min_separation]
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def loop_segments(pairs: np.ndarray, *, segment_gap: int = 10) -> np.ndarray:
    """Revisit segments of loop ``pairs`` ``(K, 2)``: runs of their later scans ``j``, where two later
    scans at most ``segment_gap`` apart are in one run.

    Returns:
        ``(S, 2)`` int64 ``[first_j, last_j]`` (inclusive), in order.
    """
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if pairs.shape[0] == 0:
        return np.zeros((0, 2), dtype=np.int64)
    j = np.unique(pairs.max(axis=1))
    breaks = np.flatnonzero(np.diff(j) > segment_gap)
    first = np.concatenate([j[:1], j[breaks + 1]])
    last = np.concatenate([j[breaks], j[-1:]])
    return np.stack([first, last], axis=1)


@dataclass(frozen=True)
class LoopScores:
    """Found loops against a drive's GT loops.

    Attributes:
        precision: the share of found pairs that are loops (``nan`` when none was found).
        recall: the share of GT revisit segments with a true found loop (``nan`` when the drive
            has none).
        true_pairs: found pairs that are loops.
        found_pairs: found pairs (after removing duplicates and ``(i, i)``).
        found_segments: GT revisit segments with a true found loop.
        segments: GT revisit segments.
    """

    precision: float
    recall: float
    true_pairs: int
    found_pairs: int
    found_segments: int
    segments: int

    def to_dict(self) -> dict:
        return {
            "precision": self.precision,
            "recall": self.recall,
            "true_pairs": self.true_pairs,
            "found_pairs": self.found_pairs,
            "found_segments": self.found_segments,
            "segments": self.segments,
        }


def loop_precision_recall(
    found_pairs: np.ndarray,
    poses: np.ndarray,
    *,
    min_separation: int = 300,
    radius: float = 5.0,
    tolerance_scans: int = 0,
    segment_gap: int = 10,
) -> LoopScores:
    """Precision and recall of found loops against the GT loops of ``poses``.

    A found pair ``(i, j)`` (either order) is *true* when a GT loop ``(i', j')`` (:func:`gt_loops`
    with ``min_separation`` and ``radius``) lies within ``tolerance_scans`` of it in both scans:
    ``|i - i'| <= tol`` and ``|j - j'| <= tol``. With the default ``tolerance_scans=0`` that is:
    the two GT positions lie within ``radius`` and the scans are ``min_separation`` or more
    apart; a pair closer in time than ``min_separation`` is no loop, and counts as false.
    Recall is over revisit segments (:func:`loop_segments`): a segment ``[a, b]`` is found when
    a true pair's later scan lies in ``[a - tol, b + tol]``.

    Args:
        found_pairs: ``(N, 2)`` scan indices into ``poses``.
        poses: ``(F, 4, 4)`` GT poses (any common world frame).
        min_separation, radius: what a GT loop is (:func:`gt_loops`).
        tolerance_scans: how many scans a found pair may be off a GT loop.
        segment_gap: what joins later scans into one segment (:func:`loop_segments`).

    Raises:
        ValueError: ``poses`` not ``(F, 4, 4)``, or a pair not two indices into them.
    """
    n = _positions(poses).shape[0]
    found = np.asarray(found_pairs, dtype=np.int64)
    if found.size == 0:
        found = np.zeros((0, 2), dtype=np.int64)
    if found.ndim != 2 or found.shape[1] != 2:
        raise ValueError(f"found pairs must be (N, 2) scan indices, got shape {found.shape}")
    if found.size and (found.min() < 0 or found.max() >= n):
        raise ValueError(f"found pairs must index the {n} poses (0..{n - 1}), got {found.min()}..{found.max()}")
    found = np.unique(np.sort(found, axis=1), axis=0)
    found = found[found[:, 0] != found[:, 1]]
    gt = gt_loops(poses, min_separation=min_separation, radius=radius)
    segments = loop_segments(gt, segment_gap=segment_gap)

    if gt.shape[0] and found.shape[0]:
        from scipy.spatial import cKDTree

        # Chebyshev distance in (i, j): both scans within the tolerance.
        dist, _ = cKDTree(gt.astype(np.float64)).query(found.astype(np.float64), k=1, p=np.inf)
        true = found[dist <= tolerance_scans]
    else:
        true = np.zeros((0, 2), dtype=np.int64)
    j = true[:, 1]
    hit = [bool(np.any((j >= a - tolerance_scans) & (j <= b + tolerance_scans))) for a, b in segments]
    return LoopScores(
        precision=true.shape[0] / found.shape[0] if found.shape[0] else float("nan"),
        recall=sum(hit) / len(hit) if hit else float("nan"),
        true_pairs=int(true.shape[0]),
        found_pairs=int(found.shape[0]),
        found_segments=int(sum(hit)),
        segments=int(segments.shape[0]),
    )
