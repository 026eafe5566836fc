"""Loop closure over a whole drive: revisits found by position, verified on local maps, solved robustly.

Batch offline estimation knows the whole drive, so every revisit can be used, past and future
alike. After the drive's first pose graph (:mod:`.refine`), loop closure

1. takes as candidates the scan pairs ``(i, j)`` far apart along the drive (``min_separation``
   scans and ``min_path_m`` metres driven) whose refined positions are within a radius that grows
   with the path between them (``radius_m + drift * path``, at most ``max_radius_m``): the drift
   the refinement can have gathered. One candidate every ``stride`` scans, the nearest scan of
   each earlier pass (:func:`position_candidates`);
2. verifies each on local maps: the ``map_half`` scans either side of ``i`` and of ``j`` (every
   ``map_step``-th), put together with the refined poses and voxelised, registered coarse then
   fine from the refined guess. A candidate is accepted on fitness, RMSE, the number of matches
   and a correction no larger than the drift radius (:func:`verify_loop`);
3. keeps the loops that agree with their neighbours: the cycle through two loops of one revisit
   and the short stretches of the drive between their ends closes within ``consistency_m`` /
   ``consistency_rad`` when both are right, whatever drift gathered between the passes; a loop
   that disagrees with most of its neighbours waits for the next round, and one with no
   neighbour is kept only if its correction is that small (:func:`consistent_loops`);
4. adds them to the drive's graph as robust edges (Cauchy weights, :mod:`.pose_graph`),
   weighted by their registration's information, solves, drops the loops the solution still
   disagrees with and solves again (up to three times);
5. repeats from 1 (``rounds``): the first solve brings other pairs close enough in space to be
   candidates, and re-registering them from better guesses closes more of the revisit.

A wrong loop must not bend the drive: the verification, the consistency check and the robust
kernel each stand in its way (tests/registration/test_loop_closure.py injects false loops).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import Field

from hapose.config import StrictModel
from hapose.geometry import inverse
from hapose.registration.icp import PairResult, correction_size, register_pair, to_cloud
from hapose.registration.pose_graph import GraphResult, PoseEdge, edge_information, optimize_pose_graph


class LoopConfig(StrictModel):
    """Loop closure's settings (``refine.loops``; ``hapose predict --loops off`` turns it off)."""

    enabled: bool = Field(True, description="close the drive's loops after its first pose graph")
    min_separation: int = Field(150, ge=1, description="scans: a candidate's two scans are at least this far apart")
    min_path_m: float = Field(50.0, ge=0, description="m driven between a candidate's two scans at least")
    radius_m: float = Field(5.0, gt=0, description="m: candidates' refined positions within this, plus the drift term")
    drift: float = Field(0.02, ge=0, description="the radius grows by this share of the path between the two scans")
    max_radius_m: float = Field(15.0, gt=0, description="m: the radius at most")
    stride: int = Field(10, ge=1, description="a candidate for every stride-th scan")
    map_half: int = Field(10, ge=0, description="scans either side of a loop's scan in its local map")
    map_step: int = Field(2, ge=1, description="every map_step-th of them")
    voxel_m: float = Field(0.4, gt=0, description="m: the local maps' voxel")
    coarse_distance: float = Field(2.0, gt=0, description="m: ICP correspondence distance of the coarse stage")
    fine_distance: float = Field(0.5, gt=0, description="m: the same for the fine stage")
    max_iterations: int = Field(30, ge=1, description="ICP iterations per stage at most")
    min_fitness: float = Field(0.6, ge=0, le=1, description="share of each map matched in the other, at least")
    max_rmse_m: float = Field(0.25, gt=0, description="m: inlier RMSE of the fine stage at most")
    min_correspondences: int = Field(2000, ge=1, description="matched points at least")
    max_correction_rad: float = Field(0.3, gt=0, description="rad: a loop turned further than this from its guess is "
                                      "rejected (the translation's bound is the drift radius)")
    consistency_m: float = Field(0.5, gt=0, description="m: how far the cycle through two neighbouring loops may miss")
    consistency_rad: float = Field(0.02, gt=0, description="rad: the same for rotation")
    neighbours: int = Field(50, ge=1, description="scans: loops this close at both ends are neighbours")
    residual_m: float = Field(0.5, gt=0, description="m: a loop the solution misses by more than this is dropped")
    residual_rad: float = Field(0.02, gt=0, description="rad: the same for rotation")
    rounds: int = Field(2, ge=1, description="candidate, verify, solve rounds at most")
    robust_scale: float = Field(10.0, gt=0, description="the Cauchy kernel's chi-square scale on loop (and long "
                                "pair) edges in the solves with loops")


@dataclass(frozen=True, eq=False)
class LoopResult:
    """One verified candidate: ``pair`` the fine registration of ``j``'s local map onto ``i``'s
    (its ``init_T_i_j`` the refined guess), ``correction`` ``(m, rad)`` from that guess,
    ``overlap`` the smaller of the two maps' matched shares, and why it was not accepted ('' if
    it was)."""

    pair: PairResult
    correction: tuple[float, float]
    overlap: float
    reason: str = ""

    @property
    def accepted(self) -> bool:
        return not self.reason

    def record(self) -> dict:
        """What ``run.json`` lists of an accepted loop."""
        return {"scans": [self.pair.i, self.pair.j], "correction_m": round(self.correction[0], 4),
                "correction_rad": round(self.correction[1], 5), "overlap": round(self.overlap, 4),
                "rmse_m": round(self.pair.rmse, 4)}


@dataclass
class LoopClosure:
    """What loop closure did: the drive's poses after it, the loops kept, and its figures."""

    poses: np.ndarray
    loops: list[LoopResult] = field(default_factory=list)
    candidates: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    rounds: int = 0
    seconds: float = 0.0
    graph_seconds: float = 0.0

    def loop_scans(self, half: int) -> set[int]:
        """The scans that take part in an accepted loop: each end and its local map's ``half`` either side."""
        out: set[int] = set()
        for r in self.loops:
            for c in (r.pair.i, r.pair.j):
                out.update(range(max(c - half, 0), min(c + half + 1, len(self.poses))))
        return out

    def summary(self) -> dict:
        """The figures ``run.json`` records."""
        return {"loops": [r.record() for r in self.loops], "candidates": self.candidates,
                "rejected": dict(self.rejected), "rejected_count": int(sum(self.rejected.values())),
                "rounds": self.rounds, "seconds": self.seconds, "graph_seconds": self.graph_seconds}


def path_lengths(poses: np.ndarray) -> np.ndarray:
    """``(F,)`` metres driven from the first scan to each, along the poses."""
    p = poses[:, :3, 3]
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])


def position_candidates(poses: np.ndarray, config: LoopConfig,
                        tried: Sequence[tuple[int, int]] = ()) -> list[tuple[int, int]]:
    """Candidate pairs ``(i, j)``, ``i < j``: for every ``stride``-th scan ``j``, the nearest scan
    of each earlier pass within the drift radius (the module docstring), leaving out pairs within
    ``stride`` scans at both ends of one in ``tried``."""
    from scipy.spatial import cKDTree

    P = poses[:, :3, 3]
    s = path_lengths(poses)
    tree = cKDTree(P)
    done = np.array(tried, dtype=np.int64).reshape(-1, 2)
    out: list[tuple[int, int]] = []
    for j in range(0, len(P), config.stride):
        near = np.array(sorted(tree.query_ball_point(P[j], config.max_radius_m)), dtype=np.int64)
        if not len(near):
            continue
        path = s[j] - s[near]
        radius = drift_radius(path, config)
        dist = np.linalg.norm(P[near] - P[j], axis=1)
        ok = (near <= j - config.min_separation) & (path >= config.min_path_m) & (dist <= radius)
        near, dist = near[ok], dist[ok]
        # one candidate a pass: runs of scans separated by gaps of min_separation or more
        breaks = np.flatnonzero(np.diff(near) >= config.min_separation) + 1
        for run, d in zip(np.split(near, breaks), np.split(dist, breaks), strict=True):
            if not len(run):
                continue
            i = int(run[np.argmin(d)])
            near_done = (np.abs(done[:, 0] - i) <= config.stride) & (np.abs(done[:, 1] - j) <= config.stride)
            if near_done.any():
                continue
            out.append((i, j))
    return out


def local_map(load_rows: Callable[[int], np.ndarray], poses: np.ndarray, centre: int, config: LoopConfig) -> Any:
    """An Open3D cloud with normals of the scans around ``centre`` in ``centre``'s frame."""
    T_c = inverse(poses[centre])
    parts = []
    offsets = range(-(config.map_half // config.map_step) * config.map_step, config.map_half + 1, config.map_step)
    for k in (centre + d for d in offsets if 0 <= centre + d < len(poses)):  # the centre always among them
        rows = np.asarray(load_rows(k), dtype=np.float64)
        T = T_c @ poses[k]
        parts.append(np.hstack([rows[:, :3] @ T[:3, :3].T + T[:3, 3], rows[:, 3:6] @ T[:3, :3].T]))
    cloud = to_cloud(np.concatenate(parts)).voxel_down_sample(config.voxel_m)
    cloud.normalize_normals()
    return cloud


def drift_radius(path_m: Any, config: LoopConfig) -> Any:
    """How far (m) a loop's correction may be, and a candidate's two scans apart: ``radius_m``
    plus ``drift`` of the path between them (m; a float or an array), at most ``max_radius_m``."""
    return np.minimum(config.radius_m + config.drift * path_m, config.max_radius_m)


def verify_loop(i: int, j: int, map_i: Any, map_j: Any, guess: np.ndarray, path_m: float,
                config: LoopConfig) -> LoopResult:
    """Register ``j``'s local map onto ``i``'s from ``guess`` (``T_i_j``), coarse then fine, and
    judge it (the module docstring, step 2)."""
    import open3d as o3d

    gate = (drift_radius(path_m, config), config.max_correction_rad)
    coarse = register_pair(i, j, map_i, map_j, guess, max_distance=config.coarse_distance,
                           max_iterations=config.max_iterations, min_fitness=0.0, max_correction=(1e9, 1e9))
    fine = register_pair(i, j, map_i, map_j, coarse.T_i_j, max_distance=config.fine_distance,
                         max_iterations=config.max_iterations, min_fitness=0.0, max_correction=(1e9, 1e9))
    fine = PairResult(i, j, fine.T_i_j, guess, fine.information, fine.fitness, fine.rmse, fine.correspondences,
                      fine.accepted, coarse.seconds + fine.seconds)
    back = o3d.pipelines.registration.evaluate_registration(map_i, map_j, config.fine_distance, inverse(fine.T_i_j))
    overlap = min(fine.fitness, float(back.fitness))
    correction = correction_size(guess, fine.T_i_j)
    reason = ""
    if correction[0] > gate[0] or correction[1] > gate[1]:
        reason = "correction"
    elif overlap < config.min_fitness or fine.correspondences < config.min_correspondences:
        reason = "overlap"
    elif fine.rmse > config.max_rmse_m:
        reason = "rmse"
    return LoopResult(fine, correction, overlap, reason)


def loop_correction(r: LoopResult, poses: np.ndarray) -> np.ndarray:
    """``(3,)`` m: where the loop puts scan j, from scan i's pose, less where ``poses`` put it."""
    return (poses[r.pair.i] @ r.pair.T_i_j)[:3, 3] - poses[r.pair.j][:3, 3]


def cycle_error(a: LoopResult, b: LoopResult, poses: np.ndarray) -> tuple[float, float]:
    """``(m, rad)``: how far two loops disagree, as the cycle ``i_a -> j_a -> j_b -> i_b -> i_a``
    of loop a, the drive's poses from ``j_a`` to ``j_b``, loop b backwards and the poses from ``i_b``
    to ``i_a`` misses the identity. Only the short stretches between the loops' ends come from the
    poses, so the test does not depend on the drift gathered between the two passes."""
    ia, ja, ib, jb = a.pair.i, a.pair.j, b.pair.i, b.pair.j
    C = a.pair.T_i_j @ (inverse(poses[ja]) @ poses[jb]) @ inverse(b.pair.T_i_j) @ (inverse(poses[ib]) @ poses[ia])
    return correction_size(np.eye(4), C)


def consistent_loops(new: Sequence[LoopResult], poses: np.ndarray, config: LoopConfig,
                     kept: Sequence[LoopResult] = ()) -> tuple[list[LoopResult], list[LoopResult]]:
    """``(consistent, inconsistent)`` of the loops ``new``, each judged against its neighbours among
    ``kept`` and ``new`` (loops within ``neighbours`` scans at both ends): it is consistent when
    the cycle through it and a neighbour (:func:`cycle_error`) closes within ``consistency_m`` /
    ``consistency_rad`` for at least half of its neighbours; a loop with no neighbour, only if its
    correction is within ``consistency_m`` itself. The loops ``kept`` are not judged again."""
    pool = list(kept) + list(new)
    if not new:
        return [], []
    ij = np.array([[r.pair.i, r.pair.j] for r in pool])
    good: list[LoopResult] = []
    bad: list[LoopResult] = []
    for k, r in enumerate(pool[len(kept):], start=len(kept)):
        near = (np.abs(ij[:, 0] - ij[k, 0]) <= config.neighbours) & (np.abs(ij[:, 1] - ij[k, 1]) <= config.neighbours)
        near[k] = False
        if not near.any():
            ok = float(np.linalg.norm(loop_correction(r, poses))) <= config.consistency_m
        else:
            agree = [all(x <= y for x, y in zip(cycle_error(r, pool[n], poses),
                                                (config.consistency_m, config.consistency_rad), strict=True))
                     for n in np.flatnonzero(near)]
            ok = 2 * sum(agree) >= len(agree)
        (good if ok else bad).append(r)
    return good, bad


def loop_edge(r: LoopResult, point_sigma: float) -> PoseEdge:
    """The loop as a robust edge of the drive's graph, weighted by its registration's information."""
    return PoseEdge(r.pair.i, r.pair.j, r.pair.T_i_j, edge_information(r.pair.T_i_j, r.pair.information, point_sigma),
                    robust=True)


def _missed(r: LoopResult, poses: np.ndarray, config: LoopConfig) -> bool:
    dt, dr = correction_size(inverse(poses[r.pair.i]) @ poses[r.pair.j], r.pair.T_i_j)
    return dt > config.residual_m or dr > config.residual_rad


def solve_with_loops(
    poses: np.ndarray,
    edges: list[PoseEdge],
    kept: list[LoopResult],
    new: list[LoopResult],
    config: LoopConfig,
    *,
    point_sigma: float,
    graph_iterations: int,
) -> tuple[np.ndarray | None, list[LoopResult], dict[str, int], list[LoopResult]]:
    """Add verified loops ``new`` to a drive's graph (``edges`` and the loops ``kept`` so far):
    the consistent ones (:func:`consistent_loops`) as robust edges, solved from ``poses``; the
    loops the solution still misses by more than ``residual_m`` / ``residual_rad`` dropped and
    the graph solved again (up to three times).

    Returns:
        ``(poses, loops, rejected, inconsistent)``: the solved ``T_world_k`` (None where no new
        loop was consistent: nothing to solve), the loops now in the graph, the count of loops
        rejected by reason (``inconsistent``: new ones; ``residual``: any the solution missed),
        and the new loops found inconsistent (their registration may hold once the drive is
        solved with the others: :func:`close_loops` judges them again next round).
    """
    rejected: dict[str, int] = {}
    good, inconsistent = consistent_loops(new, poses, config, kept)
    if inconsistent:
        rejected["inconsistent"] = len(inconsistent)
    if not good:
        return None, list(kept), rejected, inconsistent
    loops = list(kept) + good

    def solve(loops: list[LoopResult]) -> GraphResult:
        return optimize_pose_graph(poses, edges + [loop_edge(r, point_sigma) for r in loops],
                                   iterations=graph_iterations, robust_scale=config.robust_scale)

    for _ in range(3):  # solve; drop the loops the solution still misses; solve again
        graph = solve(loops)
        missed = [r for r in loops if _missed(r, graph.poses, config)]
        if not missed:
            break
        rejected["residual"] = rejected.get("residual", 0) + len(missed)
        loops = [r for r in loops if r not in missed]
    else:
        graph = solve(loops)
    return graph.poses, loops, rejected, inconsistent


def close_loops(
    load_rows: Callable[[int], np.ndarray],
    poses: np.ndarray,
    edges: list[PoseEdge],
    config: LoopConfig,
    *,
    point_sigma: float,
    graph_iterations: int,
    pool: Executor | None = None,
) -> LoopClosure:
    """Close a drive's loops (the module docstring).

    Args:
        load_rows: ``load_rows(k)`` -> scan k's rows x y z nx ny nz ... (LiDAR frame); called from
            ``pool``'s threads, so it must be safe to call from several at once (rows in memory
            are; a store's reader may not be).
        poses: ``(F, 4, 4)`` ``T_world_k``, the drive's graph solved without loops.
        edges: that graph's edges (odometry and the pairs further apart).
        config: the settings.
        point_sigma: m: scales the loops' information as the pairs' (``RefineConfig.point_sigma``).
        graph_iterations: Levenberg-Marquardt steps of each solve at most.
        pool: registers the candidates concurrently (Open3D releases the GIL); None: one by one.

    Returns:
        The :class:`LoopClosure`; its poses are ``poses`` where no loop was accepted.
    """
    t0 = time.perf_counter()
    out = LoopClosure(np.asarray(poses, dtype=np.float64).copy())
    tried: list[tuple[int, int]] = []
    accepted: list[LoopResult] = []
    pending: list[LoopResult] = []  # registered, found inconsistent: judged again on the next poses

    def reject(reason: str, n: int = 1) -> None:
        out.rejected[reason] = out.rejected.get(reason, 0) + n

    for _ in range(config.rounds):
        cands = position_candidates(out.poses, config, tried)
        if not cands and not pending:
            break
        out.rounds += 1
        out.candidates += len(cands)
        tried.extend(cands)
        s = path_lengths(out.poses)

        def verify(ij: tuple[int, int], s: np.ndarray = s, poses: np.ndarray = out.poses) -> LoopResult:
            # each candidate's two maps built for it and dropped after: memory stays that of a few maps
            i, j = ij
            return verify_loop(i, j, local_map(load_rows, poses, i, config), local_map(load_rows, poses, j, config),
                               inverse(poses[i]) @ poses[j], s[j] - s[i], config)

        results = list(pool.map(verify, cands)) if pool is not None else [verify(ij) for ij in cands]
        for r in results:
            if not r.accepted:
                reject(r.reason)
        new = [r for r in results if r.accepted] + pending
        if not new:
            break
        tg = time.perf_counter()
        solved, accepted, rejected, pending = solve_with_loops(
            out.poses, edges, accepted, new, config, point_sigma=point_sigma, graph_iterations=graph_iterations)
        out.graph_seconds += time.perf_counter() - tg
        for reason, n in rejected.items():
            if reason != "inconsistent":  # counted once, at the end, if they stay so
                reject(reason, n)
        if solved is None:
            break
        out.poses = solved
    if pending:
        reject("inconsistent", len(pending))
    out.loops = accepted
    out.seconds = time.perf_counter() - t0
    return out
