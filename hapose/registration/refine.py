"""Geometric refinement of a drive's trajectory: ICP between nearby scans, one sparse pose graph.

Given the scans of a drive (as stored: voxel-downsampled, with normals, the ground the store keeps
beside the points included) and an initial trajectory (the network's stitched windows, or the
identity), refinement

1. registers every consecutive pair ``(i, i + 1)`` with point-to-plane ICP, seeded by the
   initial trajectory's relative pose (``init="poses"``), or sequentially by the previous
   refined step (``init="constant-velocity"``); where that first guess registers poorly or its
   result disagrees with the previous refined step, the other guesses (constant velocity, the
   identity) are tried too and the best registration is kept (:mod:`.guesses`);
2. registers the pairs further apart (``offsets``: by default 2, 4, 10, 20 and 40 scans
   apart), seeded by composing the refined consecutive steps between them, which are closer
   than any initial guess; they are what holds a long drive's drift down, as a local map does
   for scan-to-map odometry. A pair ``d`` scans apart starts at every ``d // pairs_spanning``-th
   scan only (every 10th for 40 apart): about ``pairs_spanning`` of them span each scan, and one
   starting at every scan would cost as much again for constraints that barely differ;
3. puts all of them in one pose graph over the whole drive (:mod:`.pose_graph`): consecutive
   pairs as odometry edges, the others as robust edges, each with its ICP information; a
   consecutive pair that no guess registers keeps its first guess as a weak edge, so the graph
   stays connected, and its scan is marked weak (:mod:`.quality`);
4. closes the drive's loops (:mod:`.loops`, ``loops.enabled``): revisits found by position,
   verified on local maps, added to the same graph as robust edges, solved again.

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
from hapose.registration.guesses import GuessPolicy, StepChoice, choose_step
from hapose.registration.icp import PairResult, register_pair, to_cloud
from hapose.registration.loops import LoopClosure, LoopConfig, close_loops
from hapose.registration.pose_graph import PoseEdge, edge_information, optimize_pose_graph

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
        1.0, gt=0,
        description="ICP correspondence distance (m) of the consecutive pairs; a coarse stage only where no guess "
                    "registers (coarse_distance)"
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
    guesses: tuple[Literal["constant-velocity", "identity"], ...] = Field(
        ("constant-velocity", "identity"),
        description="the other guesses a consecutive pair starts from where its first registers poorly or its result "
                    "disagrees with constant velocity; (): the first guess only",
    )
    retry_fitness: float = Field(
        0.5, ge=0, le=1, description="a consecutive pair's first guess registering below this fitness tries the others"
    )
    basin_m: float = Field(
        0.5, gt=0, description="m: a first result further than this from the constant-velocity step tries the others"
    )
    basin_rad: float = Field(0.05, gt=0, description="rad: the same for rotation")
    duplicate_m: float = Field(0.1, ge=0, description="m: a guess this close to one already tried is not tried again")
    duplicate_rad: float = Field(0.01, ge=0, description="rad: the same for rotation")
    coarse_distance: float = Field(
        3.0, ge=0,
        description="m: where no guess of a consecutive pair registers, each is registered again from a coarse ICP "
                    "at this correspondence distance first (its correction up to coarse_correction_m); 0: not",
    )
    coarse_correction_m: float = Field(
        5.0, gt=0, description="m: how far that coarse stage may move a guess at most"
    )
    weak_eigenvalue: float = Field(
        0.01, ge=0, le=1 / 3,
        description="a scan whose registration constrains some direction less than this (the smallest eigenvalue of "
                    "its per-point translation information, at most 1/3) is marked weak",
    )
    max_correction_m: float = Field(2.0, gt=0, description="a pair moved further than this from its guess is dropped")
    max_correction_rad: float = Field(0.2, gt=0, description="the same for rotation")
    point_sigma: float = Field(0.1, gt=0, description="m: scales ICP's per-point information into edge weights")
    fallback_sigma_m: float = Field(0.5, gt=0, description="m: weight of the initial guess where ICP failed")
    fallback_sigma_rad: float = Field(0.02, gt=0, description="rad: the same for rotation")
    graph_iterations: int = Field(20, ge=1, description="Levenberg-Marquardt steps of the drive's pose graph at most")
    threads: int = Field(0, ge=0, description="pairs registered at once; 0 = one per core")
    loops: LoopConfig = Field(default_factory=LoopConfig, description="loop closure over the whole drive")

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
        pairs: every registered pair kept (the consecutive pairs' chosen registrations first).
        steps: per consecutive pair ``(i, i + 1)``, which guess it kept and which it tried.
        seconds: wall time of the whole refinement (ICP, graph, reading scans through the loader).
        graph_seconds: of which the pose graph.
        graph_iterations: its Levenberg-Marquardt steps.
        weak_eigenvalue: the threshold that marks a scan weak (:func:`.quality.scan_quality`).
    """

    poses_velo: np.ndarray
    pairs: list[PairResult] = field(default_factory=list)
    seconds: float = 0.0
    graph_seconds: float = 0.0
    graph_iterations: int = 0
    steps: list[StepChoice] = field(default_factory=list)
    weak_eigenvalue: float = 0.0
    loops: LoopClosure | None = None
    loop_map_half: int = 0

    def quality(self) -> dict[str, np.ndarray]:
        """Per scan, how it was registered (:func:`.quality.scan_quality`)."""
        from hapose.registration.quality import scan_quality

        loop_scans = self.loops.loop_scans(self.loop_map_half) if self.loops is not None else set()
        return scan_quality(self.steps, len(self.poses_velo), self.weak_eigenvalue, sorted(loop_scans))

    def summary(self) -> dict:
        """The figures ``run.json`` records (JSON-serialisable)."""
        from hapose.registration.quality import weak_scans

        acc = [p for p in self.pairs if p.accepted]
        won: dict[str, int] = {}
        tried: dict[str, int] = {}
        for c in self.steps:
            won[c.guess] = won.get(c.guess, 0) + 1
            for g in c.tried:
                tried[g] = tried.get(g, 0) + 1
        return {
            "pairs": len(self.pairs),
            "pairs_accepted": len(acc),
            "pairs_dropped": [[p.i, p.j] for p in self.pairs if not p.accepted],
            "guesses_won": won,
            "guesses_tried": tried,
            "weak_scans": weak_scans(self.quality()),
            "median_fitness": float(np.median([p.fitness for p in acc])) if acc else None,
            "median_rmse_m": float(np.median([p.rmse for p in acc])) if acc else None,
            "icp_seconds": float(sum(p.seconds for p in self.pairs)),
            "graph_seconds": self.graph_seconds,
            "graph_iterations": self.graph_iterations,
            "loop_closure": self.loops.summary() if self.loops is not None else None,
            "seconds": self.seconds,
        }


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
    poses_name: str = "poses",
    on_pairs: Callable[[int], None] | None = None,
) -> RefineResult:
    """Refine a drive's trajectory; see the module docstring.

    Args:
        load_rows: ``load_rows(i)`` -> scan i's rows ``(N, >=6)`` x y z nx ny nz ... (LiDAR frame);
            loop closure calls it from several threads at once (rows held in memory are safe).
        num_scans: F.
        init_poses: ``(F, 4, 4)`` ``T_velo0_veloi``, the initial trajectory (``init="poses"``);
            ignored with ``init="constant-velocity"``.
        config: the settings (default :class:`RefineConfig`).
        init: where the consecutive pairs' first guesses come from.
        poses_name: the name ``init_poses``'s steps get in :attr:`RefineResult.steps` and
            ``run.json`` (``network`` in ``hapose predict``).
        on_pairs: optional ``callback(n)`` after each block of registered pairs.

    Returns:
        The refined :class:`RefineResult`.
    """
    config = config or RefineConfig()
    t0 = time.perf_counter()
    F = int(num_scans)
    if F < 2:
        return RefineResult(np.eye(4)[None].repeat(max(F, 1), 0), [], 0.0, weak_eigenvalue=config.weak_eigenvalue)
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
    policy = GuessPolicy(
        alternates=tuple(g for g in config.guesses if not (init == "constant-velocity" and g == init)),
        retry_fitness=config.retry_fitness, basin=(config.basin_m, config.basin_rad),
        duplicate=(config.duplicate_m, config.duplicate_rad), max_distance=config.max_distance)
    clouds = _Clouds(load_rows)
    choices: list[StepChoice] = []
    far: list[PairResult] = []
    d_max = max(config.offsets)
    block = max(8 * threads, 2 * d_max)
    with ThreadPoolExecutor(max_workers=threads) as pool:
        # 1. consecutive pairs, block by block (so only a block's clouds are held): the first
        # guesses at once where they are known up front, then in order, the others where needed
        for b in range(0, F - 1, block):
            idx = range(b, min(b + block, F - 1))
            for i in range(idx.start, idx.stop + 1):
                clouds(i)
            firsts = [pool.submit(register_pair, i, i + 1, clouds(i), clouds(i + 1), guesses[i], **kw)
                      for i in idx] if guesses is not None else None
            for n, i in enumerate(idx):
                velocity = choices[-1].step if choices else None

                def register(T: np.ndarray, i: int = i) -> PairResult:
                    return register_pair(i, i + 1, clouds(i), clouds(i + 1), T, **kw)

                def register_coarse(T: np.ndarray, i: int = i) -> PairResult:
                    c = register_pair(i, i + 1, clouds(i), clouds(i + 1), T, **{
                        **kw, "max_distance": config.coarse_distance, "min_fitness": 0.0,
                        "max_correction": (config.coarse_correction_m, config.max_correction_rad)})
                    if not c.accepted:
                        return c
                    p = register_pair(i, i + 1, clouds(i), clouds(i + 1), c.T_i_j, **kw)
                    # its guess is the one it started from: the drive's weak edge, if it fails, is that guess
                    return PairResult(p.i, p.j, p.T_i_j, T, p.information, p.fitness, p.rmse, p.correspondences,
                                      p.accepted, c.seconds + p.seconds)

                if firsts is not None:
                    first, name = firsts[n].result(), poses_name
                else:
                    first = register(np.eye(4) if velocity is None else velocity)
                    name = "identity" if velocity is None else "constant-velocity"
                choices.append(choose_step(first, name, velocity, policy, register,
                                           register_coarse if config.coarse_distance else None))
            if on_pairs is not None:
                on_pairs(len(idx))
            # 2. the pairs further apart whose scans are all loaded now, seeded by the refined steps
            far.extend(_register_far(pool, clouds, [c.step for c in choices], config.offsets, config.pairs_spanning,
                                     {**kw, "max_distance": config.far_distance}, range(idx.start + 1, idx.stop + 1)))
            clouds.drop_below(idx.stop + 1 - d_max)
    steps = [c.pair for c in choices]
    step_T = [c.step for c in choices]
    chain = np.tile(np.eye(4), (F, 1, 1))
    for i, T in enumerate(step_T):
        chain[i + 1] = chain[i] @ T
    fallback = np.diag([1 / config.fallback_sigma_rad**2] * 3 + [1 / config.fallback_sigma_m**2] * 3)
    edges = []
    for p in steps:
        if p.accepted:
            edges.append(PoseEdge(p.i, p.j, p.T_i_j, edge_information(p.T_i_j, p.information, config.point_sigma)))
        else:
            logger.info("pair %d-%d not registered (fitness %.2f); its first guess stays", p.i, p.j, p.fitness)
            edges.append(PoseEdge(p.i, p.j, p.init_T_i_j, fallback))
    edges += [PoseEdge(p.i, p.j, p.T_i_j, edge_information(p.T_i_j, p.information, config.point_sigma), robust=True)
              for p in far if p.accepted]
    tg = time.perf_counter()
    graph = optimize_pose_graph(chain, edges, iterations=config.graph_iterations)
    graph_seconds = time.perf_counter() - tg
    world = graph.poses
    loops = None
    if config.loops.enabled:
        # 4. the drive's loops, as robust edges of the same graph (.loops)
        with ThreadPoolExecutor(max_workers=threads) as pool:
            loops = close_loops(load_rows, world, edges, config.loops, point_sigma=config.point_sigma,
                                graph_iterations=config.graph_iterations, pool=pool)
        world = loops.poses
        graph_seconds += loops.graph_seconds
    poses = np.einsum("ab,kbc->kac", inverse(world[0]), world)
    poses[0] = np.eye(4)
    return RefineResult(poses, steps + far, time.perf_counter() - t0, graph_seconds, graph.iterations,
                        choices, config.weak_eigenvalue, loops, config.loops.map_half)


def _register_far(pool, clouds: _Clouds, step_T: list[np.ndarray], offsets, spanning: int, kw: dict,
                  new: range) -> list[PairResult]:
    """Pairs ``(j - d, j)`` for ``d > 1`` in ``offsets`` and the scans ``j`` in ``new`` (the scans
    whose step was just registered, so each pair is registered once) that are multiples of
    ``d // spanning``, seeded by the composed refined steps ``step_T`` between them."""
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
