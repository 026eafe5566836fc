"""Geometric refinement of a drive's trajectory: ICP between nearby scans, one sparse pose graph.

Given the scans of a drive (as stored: voxel-downsampled, with normals, the ground the store keeps
beside the points included) and an initial trajectory (the network's stitched windows, or the
identity), refinement

1. registers every consecutive pair ``(i, i + 1)`` with point-to-plane ICP, seeded by the
   initial trajectory's relative pose (``init="poses"``), or sequentially by the previous
   refined step (``init="constant-velocity"``);
2. registers the pairs further apart (``offsets``: by default 2, 4, 10, 20 and 40 scans
   apart), seeded by composing the refined consecutive steps between them, which are closer
   than any initial guess; they are what holds a long drive's drift down, as a local map does
   for scan-to-map odometry. A pair ``d`` scans apart starts at every ``d // pairs_spanning``-th
   scan only (every 10th for 40 apart): about ``pairs_spanning`` of them span each scan, and one
   starting at every scan would cost as much again for constraints that barely differ;
3. puts all of them in one pose graph over the whole drive (:mod:`.pose_graph`): consecutive
   pairs as odometry edges, the others as robust edges, each with its ICP information; a
   consecutive pair that ICP could not register keeps the initial guess as a weak edge, so the
   graph stays connected.

Every window of the drive is a connected piece of that graph, so the windows are fused through
their shared scans and the pairs that cross them instead of being chained, and a window-sized
drive gets exactly its window's graph. Pairs run in threads (Open3D releases the GIL in ICP).
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from pydantic import Field, field_validator

from hapose.config import StrictModel
from hapose.geometry import inverse
from hapose.registration.icp import PairResult, register_pair, to_cloud
from hapose.registration.pose_graph import PoseEdge, optimize_pose_graph, skew

logger = logging.getLogger(__name__)

#: Where the consecutive pairs' initial guesses come from.
Init = Literal["poses", "constant-velocity"]


class RefineConfig(StrictModel):
    """The refinement's settings; ``run.json`` records them (``hapose predict --refine icp``)."""

    method: Literal["icp"] = "icp"
    offsets: tuple[int, ...] = Field(
        (1, 2, 4, 10, 20, 40), min_length=1,
        description="pairs (i, i + d) registered, for each d; 1 must be among them (the longer ones hold drift down)",
    )
    pairs_spanning: int = Field(
        4, ge=0,
        description="a long pair (i, i + d) starts at every (d // pairs_spanning)-th scan, so about this many pairs "
                    "of each offset span a scan; 0: every scan",
    )
    max_distance: float = Field(
        1.0, gt=0, description="ICP correspondence distance (m) of the consecutive pairs; one stage, no coarse one"
    )
    far_distance: float = Field(
        0.5, gt=0, description="the same for the pairs further apart, which start from the refined steps"
    )
    max_iterations: int = Field(30, ge=1, description="ICP iterations per pair at most")
    tolerance: float = Field(
        1e-4, gt=0, description="ICP stops once an iteration changes fitness and RMSE by less than this share"
    )
    min_fitness: float = Field(0.3, ge=0, le=1, description="share of matched points below which a pair is dropped")
    min_correspondences: int = Field(
        100, ge=1, description="matched points below which a pair is dropped, whatever their share (a near-empty scan)"
    )
    max_correction_m: float = Field(2.0, gt=0, description="a pair moved further than this from its guess is dropped")
    max_correction_rad: float = Field(0.2, gt=0, description="the same for rotation")
    point_sigma: float = Field(0.1, gt=0, description="m: scales ICP's per-point information into edge weights")
    fallback_sigma_m: float = Field(0.5, gt=0, description="m: weight of the initial guess where ICP failed")
    fallback_sigma_rad: float = Field(0.02, gt=0, description="rad: the same for rotation")
    graph_iterations: int = Field(20, ge=1, description="Gauss-Newton steps of the drive's pose graph at most")
    threads: int = Field(0, ge=0, description="pairs registered at once; 0 = one per core")

    @field_validator("offsets")
    @classmethod
    def _has_one(cls, v: tuple[int, ...]) -> tuple[int, ...]:
        if 1 not in v or any(d < 1 for d in v):
            raise ValueError("offsets are scan distances >= 1 and must include 1 (the consecutive pairs)")
        return tuple(sorted(set(v)))


@dataclass
class RefineResult:
    """A refined trajectory.

    Attributes:
        poses_velo: ``(F, 4, 4)`` ``T_velo0_veloi``, the first the identity.
        pairs: every registered pair.
        seconds: wall time of the whole refinement (ICP, graph, reading scans through the loader).
        graph_seconds: of which the pose graph.
        graph_iterations: its Gauss-Newton steps.
    """

    poses_velo: np.ndarray
    pairs: list[PairResult] = field(default_factory=list)
    seconds: float = 0.0
    graph_seconds: float = 0.0
    graph_iterations: int = 0

    def summary(self) -> dict:
        """The figures ``run.json`` records (JSON-serialisable)."""
        acc = [p for p in self.pairs if p.accepted]
        return {
            "pairs": len(self.pairs),
            "pairs_accepted": len(acc),
            "pairs_dropped": [[p.i, p.j] for p in self.pairs if not p.accepted],
            "median_fitness": float(np.median([p.fitness for p in acc])) if acc else None,
            "median_rmse_m": float(np.median([p.rmse for p in acc])) if acc else None,
            "icp_seconds": float(sum(p.seconds for p in self.pairs)),
            "graph_seconds": self.graph_seconds,
            "graph_iterations": self.graph_iterations,
            "seconds": self.seconds,
        }


def _edge_information(p: PairResult, sigma: float) -> np.ndarray:
    """ICP's information (left perturbation of ``T_i_j`` in frame i) in the coordinates of the
    pose graph's error, ``e = M delta`` with ``M = [[R^T, 0], [-[t]x, I]]``, scaled by ``sigma``."""
    R, t = p.T_i_j[:3, :3], p.T_i_j[:3, 3]
    M_inv = np.zeros((6, 6))
    M_inv[:3, :3] = R
    M_inv[3:, :3] = skew(t) @ R
    M_inv[3:, 3:] = np.eye(3)
    return M_inv.T @ p.information @ M_inv / sigma**2


class _Clouds:
    """Open3D clouds of the scans, built on first use and dropped once no pair needs them."""

    def __init__(self, load: Callable[[int], np.ndarray]):
        self.load = load
        self._cache: dict[int, Any] = {}

    def __call__(self, i: int):
        if i not in self._cache:
            self._cache[i] = to_cloud(self.load(i))
        return self._cache[i]

    def drop_below(self, i: int) -> None:
        for k in [k for k in self._cache if k < i]:
            del self._cache[k]


def refine_trajectory(
    load_rows: Callable[[int], np.ndarray],
    num_scans: int,
    init_poses: np.ndarray | None,
    config: RefineConfig | None = None,
    *,
    init: Init = "poses",
    on_pairs: Callable[[int], None] | None = None,
) -> RefineResult:
    """Refine a drive's trajectory; see the module docstring.

    Args:
        load_rows: ``load_rows(i)`` -> scan i's rows ``(N, >=6)`` x y z nx ny nz ... (LiDAR frame).
        num_scans: F.
        init_poses: ``(F, 4, 4)`` ``T_velo0_veloi``, the initial trajectory (``init="poses"``);
            ignored with ``init="constant-velocity"``.
        config: the settings (default :class:`RefineConfig`).
        init: where the consecutive pairs' guesses come from.
        on_pairs: optional ``callback(n)`` after each block of registered pairs.

    Returns:
        The refined :class:`RefineResult`.
    """
    config = config or RefineConfig()
    t0 = time.perf_counter()
    F = int(num_scans)
    if F < 2:
        return RefineResult(np.eye(4)[None].repeat(max(F, 1), 0), [], 0.0)
    if init == "poses":
        if init_poses is None or len(init_poses) != F:
            raise ValueError(f"init 'poses' needs init_poses of shape ({F}, 4, 4)")
        T_init = np.asarray(init_poses, dtype=np.float64)
        guesses = np.array([inverse(T_init[i]) @ T_init[i + 1] for i in range(F - 1)])
    elif init == "constant-velocity":
        guesses = None
    else:
        raise ValueError(f"init {init!r}: expected poses or constant-velocity")
    threads = config.threads or os.cpu_count() or 1
    kw: dict[str, Any] = dict(
        max_distance=config.max_distance, max_iterations=config.max_iterations, min_fitness=config.min_fitness,
        min_correspondences=config.min_correspondences, tolerance=config.tolerance,
        max_correction=(config.max_correction_m, config.max_correction_rad))
    clouds = _Clouds(load_rows)
    steps: list[PairResult] = []
    far: list[PairResult] = []
    d_max = max(config.offsets)
    block = max(8 * threads, 2 * d_max)
    with ThreadPoolExecutor(max_workers=threads) as pool:
        # 1. consecutive pairs, block by block (so only a block's clouds are held)
        for b in range(0, F - 1, block):
            idx = range(b, min(b + block, F - 1))
            for i in range(idx.start, idx.stop + 1):
                clouds(i)
            if guesses is not None:
                futures = [pool.submit(register_pair, i, i + 1, clouds(i), clouds(i + 1), guesses[i], **kw)
                           for i in idx]
                steps.extend(f.result() for f in futures)
            else:
                for i in idx:
                    prev = steps[-1].T_i_j if steps and steps[-1].accepted else (
                        steps[-1].init_T_i_j if steps else np.eye(4))
                    steps.append(register_pair(i, i + 1, clouds(i), clouds(i + 1), prev, **kw))
            if on_pairs is not None:
                on_pairs(len(idx))
            # 2. the pairs further apart whose scans are all loaded now, seeded by the refined steps
            far.extend(_register_far(pool, clouds, steps, config.offsets, config.pairs_spanning,
                                     {**kw, "max_distance": config.far_distance}, range(idx.start + 1, idx.stop + 1)))
            clouds.drop_below(idx.stop + 1 - d_max)
    step_T = [p.T_i_j if p.accepted else p.init_T_i_j for p in steps]
    chain = np.tile(np.eye(4), (F, 1, 1))
    for i, T in enumerate(step_T):
        chain[i + 1] = chain[i] @ T
    fallback = np.diag([1 / config.fallback_sigma_rad**2] * 3 + [1 / config.fallback_sigma_m**2] * 3)
    edges = []
    for p in steps:
        if p.accepted:
            edges.append(PoseEdge(p.i, p.j, p.T_i_j, _edge_information(p, config.point_sigma)))
        else:
            logger.info("pair %d-%d not registered (fitness %.2f); the initial guess stays", p.i, p.j, p.fitness)
            edges.append(PoseEdge(p.i, p.j, p.init_T_i_j, fallback))
    edges += [PoseEdge(p.i, p.j, p.T_i_j, _edge_information(p, config.point_sigma), robust=True)
              for p in far if p.accepted]
    tg = time.perf_counter()
    graph = optimize_pose_graph(chain, edges, iterations=config.graph_iterations)
    graph_seconds = time.perf_counter() - tg
    poses = np.einsum("ab,kbc->kac", inverse(graph.poses[0]), graph.poses)
    poses[0] = np.eye(4)
    return RefineResult(poses, steps + far, time.perf_counter() - t0, graph_seconds, graph.iterations)


def _register_far(pool, clouds: _Clouds, steps: list[PairResult], offsets, spanning: int, kw: dict,
                  new: range) -> list[PairResult]:
    """Pairs ``(j - d, j)`` for ``d > 1`` in ``offsets`` and the scans ``j`` in ``new`` (the scans
    whose step was just registered, so each pair is registered once) that are multiples of
    ``d // spanning``, seeded by the composed refined steps between them."""
    step_T = [p.T_i_j if p.accepted else p.init_T_i_j for p in steps]
    futures = []
    for j in new:
        for d in offsets:
            i = j - d
            if d == 1 or i < 0 or (spanning and j % max(1, d // spanning)):
                continue
            T = np.eye(4)
            for k in range(i, j):
                T = T @ step_T[k]
            futures.append(pool.submit(register_pair, i, j, clouds(i), clouds(j), T, **kw))
    return [f.result() for f in futures]
