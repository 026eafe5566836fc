"""``open3d-multiway``: Open3D's multiway registration, run the way the seed paper ran it.

For every window of W scans (default 10; consecutive windows share one scan):

1. each scan is voxel-downsampled (``voxel_size``, default 0.05 m) and gets normals from Open3D's
   default estimator (30 nearest neighbours);
2. every pair ``(i, j)``, ``i < j``, is registered with point-to-plane ICP from the identity,
   coarse (correspondences up to 15 x voxel), then fine from the coarse result (1.5 x voxel), and
   gets the information matrix ``get_information_matrix_from_point_clouds`` at the fine distance;
3. a pose graph takes one node per scan (initialised by chaining the consecutive pairs), the
   consecutive pairs as odometry edges and all other pairs as uncertain loop-closure edges:
   W (W - 1) / 2 edges;
4. ``global_optimization`` with Levenberg-Marquardt, the fine distance as its correspondence
   distance, ``edge_prune_threshold`` 0.25, node 0 as reference and Open3D's default criteria.

Windows are chained into a whole-drive trajectory through their shared scan. The pairs of a window
are independent: with a dask client they run in parallel, one single-threaded Open3D per worker,
and give bit-identical results to a serial run (which also keeps Open3D to one thread).
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from pydantic import Field

from hapose.baselines.base import BaselineResult, ScanSource
from hapose.config import StrictModel
from hapose.geometry import relative_to_first
from hapose.trajectories.stitch import stitch_chain, window_starts

if TYPE_CHECKING:
    from distributed import Future

logger = logging.getLogger(__name__)


class MultiwayConfig(StrictModel):
    """Parameters of ``open3d-multiway``; the defaults are the seed paper's."""

    voxel_size: float = Field(0.05, gt=0.0, description="voxel edge (m) of the downsampling")
    window: int = Field(10, ge=2, description="scans per window W")
    coarse_factor: float = Field(15.0, gt=0.0, description="coarse ICP correspondence distance, in voxels")
    fine_factor: float = Field(1.5, gt=0.0, description="fine ICP correspondence distance, in voxels")
    edge_prune_threshold: float = Field(0.25, ge=0.0, le=1.0)
    kitti_correction: bool = Field(False, description="apply KITTI's vertical-angle fix first (the seed paper did not)")
    correction_angle_deg: float = 0.205

    @property
    def coarse_distance(self) -> float:
        return self.coarse_factor * self.voxel_size

    @property
    def fine_distance(self) -> float:
        return self.fine_factor * self.voxel_size

    @property
    def usable_range(self) -> tuple[float, float]:
        """The distances (m, both excluded) of the points that count as measured: not at the
        sensor's origin (a zeroed point), not beyond the 10 km of a damaged file (as preprocessing)."""
        from hapose.preprocess.steps import PLAUSIBLE_RANGE

        return 0.0, PLAUSIBLE_RANGE


@dataclass(frozen=True)
class PreparedCloud:
    """One scan ready for registration: ``points`` ``(M, 6)`` float64 x y z nx ny nz (LiDAR
    frame, downsampled) and the seconds its preparation took."""

    points: np.ndarray
    seconds: float = 0.0


@dataclass(frozen=True)
class PairRegistration:
    """ICP of source scan ``i`` onto target scan ``j`` of a window.

    Attributes:
        transformation: ``(4, 4)`` ``T_j_i``, maps points of scan i into scan j's frame.
        information: ``(6, 6)`` Open3D's information matrix at the fine distance.
        fitness: share of source points with a fine correspondence.
        inlier_rmse: RMSE (m) of those correspondences.
        seconds: wall time of both ICP stages and the information matrix.
    """

    transformation: np.ndarray
    information: np.ndarray
    fitness: float
    inlier_rmse: float
    seconds: float = 0.0


@dataclass(frozen=True)
class WindowRegistration:
    """One optimised window: ``poses`` ``(w, 4, 4)`` ``T_first_k``, the graph's edge count before
    and after pruning, and its pairs (keyed ``(i, j)``, window-local indices)."""

    poses: np.ndarray
    edges: int
    edges_kept: int
    pairs: dict[tuple[int, int], PairRegistration]


@contextlib.contextmanager
def single_threaded_open3d():
    """Keep Open3D to one thread inside the block (restored after).

    The parallelism of this baseline comes from processes; one thread per process also makes the
    ICP's reductions run in one fixed order, so serial and parallel runs agree to the bit.
    """
    import open3d as o3d

    threads = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(1)
    try:
        yield
    finally:
        o3d.utility.set_max_threads(threads)


def prepare_cloud(points: np.ndarray, config: MultiwayConfig) -> PreparedCloud:
    """Downsample one scan and estimate its normals (Open3D's default: 30 nearest neighbours).

    Args:
        points: ``(N, 3+)`` x y z [reflectance ...] in the LiDAR frame.
        config: the voxel size and whether to apply KITTI's vertical-angle fix.

    Returns:
        The cloud as ``(M, 6)`` x y z nx ny nz.
    """
    from hapose.preprocess.steps import correct_vertical_angle, voxel_downsample

    t0 = time.perf_counter()
    pts = np.asarray(points, dtype=np.float32)
    if pts.shape[1] == 3:
        pts = np.hstack([pts, np.zeros((len(pts), 1), dtype=np.float32)])
    if config.kitti_correction:
        pts = correct_vertical_angle(pts, config.correction_angle_deg)
    down = voxel_downsample(pts, config.voxel_size)
    pcd = _cloud(down[:, :3])
    pcd.estimate_normals()
    out = np.hstack([np.asarray(pcd.points), np.asarray(pcd.normals)])
    return PreparedCloud(points=out, seconds=time.perf_counter() - t0)


def _cloud(xyz: np.ndarray, normals: np.ndarray | None = None):
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(xyz, dtype=np.float64)))
    if normals is not None:
        pcd.normals = o3d.utility.Vector3dVector(np.ascontiguousarray(normals, dtype=np.float64))
    return pcd


def register_pair(source: PreparedCloud, target: PreparedCloud, config: MultiwayConfig) -> PairRegistration:
    """Coarse-then-fine point-to-plane ICP of ``source`` onto ``target`` from the identity, and
    the information matrix of the result."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    t0 = time.perf_counter()
    src = _cloud(source.points[:, :3], source.points[:, 3:6])
    tgt = _cloud(target.points[:, :3], target.points[:, 3:6])
    plane = reg.TransformationEstimationPointToPlane()
    coarse = reg.registration_icp(src, tgt, config.coarse_distance, np.eye(4), plane)
    fine = reg.registration_icp(src, tgt, config.fine_distance, coarse.transformation, plane)
    T = np.asarray(fine.transformation, dtype=np.float64).copy()
    info = np.asarray(reg.get_information_matrix_from_point_clouds(src, tgt, config.fine_distance, T), dtype=np.float64)
    return PairRegistration(T, info.copy(), float(fine.fitness), float(fine.inlier_rmse), time.perf_counter() - t0)


def window_pairs(w: int) -> list[tuple[int, int]]:
    """Every pair ``(i, j)``, ``0 <= i < j < w``, in the order the graph receives them."""
    return [(i, j) for i in range(w) for j in range(i + 1, w)]


def build_pose_graph(pairs: dict[tuple[int, int], PairRegistration], num_scans: int):
    """The window's Open3D pose graph.

    Node k starts at the chained odometry ``T_0_k``; pair ``(i, i + 1)`` is an odometry edge,
    every other pair an uncertain loop-closure edge. Open3D's edge from source node i to target
    node j carries ``T_j_i``.
    """
    import open3d as o3d

    reg = o3d.pipelines.registration
    graph = reg.PoseGraph()
    T_k_0 = np.eye(4)  # maps scan 0's frame into scan k's
    graph.nodes.append(reg.PoseGraphNode(np.eye(4)))
    for k in range(1, num_scans):
        T_k_0 = pairs[(k - 1, k)].transformation @ T_k_0
        graph.nodes.append(reg.PoseGraphNode(np.linalg.inv(T_k_0)))
    for i, j in window_pairs(num_scans):
        p = pairs[(i, j)]
        graph.edges.append(reg.PoseGraphEdge(i, j, p.transformation, p.information, uncertain=(j != i + 1)))
    return graph


def optimize_pose_graph(graph, config: MultiwayConfig) -> tuple[np.ndarray, int]:
    """Levenberg-Marquardt ``global_optimization`` of a window's graph in place.

    Returns:
        ``(poses (w, 4, 4) T_first_k, edges kept after pruning)``.
    """
    import open3d as o3d

    reg = o3d.pipelines.registration
    option = reg.GlobalOptimizationOption(
        max_correspondence_distance=config.fine_distance,
        edge_prune_threshold=config.edge_prune_threshold,
        reference_node=0,
    )
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        reg.global_optimization(graph, reg.GlobalOptimizationLevenbergMarquardt(),
                                reg.GlobalOptimizationConvergenceCriteria(), option)
    return relative_to_first(np.stack([np.asarray(n.pose) for n in graph.nodes])), len(graph.edges)


def register_window(clouds: list[PreparedCloud], config: MultiwayConfig) -> WindowRegistration:
    """Multiway registration of one window of prepared scans, serially."""
    pairs = {(i, j): register_pair(clouds[i], clouds[j], config) for i, j in window_pairs(len(clouds))}
    return _optimize_window(pairs, len(clouds), config)


def _optimize_window(pairs: dict, w: int, config: MultiwayConfig) -> WindowRegistration:
    if w == 1:
        return WindowRegistration(np.eye(4)[None], 0, 0, pairs)
    graph = build_pose_graph(pairs, w)
    edges = len(graph.edges)
    poses, kept = optimize_pose_graph(graph, config)
    return WindowRegistration(poses, edges, kept, pairs)


# Worker tasks: module-level so they pickle; each pins its process's Open3D to one thread.
def _prepare_task(source: ScanSource, index: int, config: MultiwayConfig) -> PreparedCloud:
    import open3d as o3d

    o3d.utility.set_max_threads(1)
    return prepare_cloud(source.load_scan(index), config)


def _pair_task(source: PreparedCloud, target: PreparedCloud, config: MultiwayConfig) -> PairRegistration:
    import open3d as o3d

    o3d.utility.set_max_threads(1)
    return register_pair(source, target, config)


def _prepare_seconds(cloud: PreparedCloud) -> float:
    return cloud.seconds


class Open3DMultiway:
    """The ``open3d-multiway`` baseline.

    Args:
        config: its parameters (default: the seed paper's).
        client: a dask.distributed client to run the pairs on; ``None`` runs serially in this
            process.
    """

    name = "open3d-multiway"

    def __init__(self, config: MultiwayConfig | None = None, client=None):
        self._config = config or MultiwayConfig()
        self.client = client

    @property
    def config(self) -> MultiwayConfig:
        return self._config

    def version(self) -> str:
        import open3d as o3d

        return f"open3d {o3d.__version__}"

    def estimate(self, source: ScanSource, *, progress: bool = False, desc: str = "") -> BaselineResult:
        """Register every window of ``source`` and chain them; see the module docstring.

        Returns:
            Poses ``T_velo0_veloi``; ``details["window_graphs"]`` lists per window its start, edges
            and edges kept after pruning.
        """
        from tqdm.auto import tqdm

        F = len(source)
        w = min(self.config.window, F)
        starts = window_starts(F, w, max(w - 1, 1))
        npairs = len(window_pairs(w))
        t0 = time.perf_counter()
        bar = tqdm(total=len(starts) * npairs, desc=desc or self.name, unit="pair", disable=not progress)
        run = self._run_dask if self.client is not None else self._run_serial
        window_poses: list[np.ndarray] = [np.empty(0)] * len(starts)
        info = []
        worker_seconds = 0.0
        for k, pairs, prep_seconds in run(source, starts, w, bar.update):
            win = _optimize_window(pairs, w, self.config)
            window_poses[k] = win.poses
            worker_seconds += prep_seconds + sum(p.seconds for p in pairs.values())
            info.append({"start": starts[k], "edges": win.edges, "edges_kept": win.edges_kept})
            bar.set_postfix(windows=f"{k + 1}/{len(starts)}")
        bar.close()
        poses = stitch_chain(F, starts, window_poses)
        seconds = time.perf_counter() - t0
        return BaselineResult(poses_velo=poses, windows=len(starts), seconds=seconds,
                              worker_seconds=worker_seconds if self.client is not None else seconds,
                              details={"window_graphs": info})

    def _run_serial(self, source: ScanSource, starts: list[int], w: int, on_pair) -> Iterator[tuple[int, dict, float]]:
        clouds: dict[int, PreparedCloud] = {}
        with single_threaded_open3d():
            for k, s in enumerate(starts):
                prep = 0.0
                for i in range(s, s + w):
                    if i not in clouds:
                        clouds[i] = prepare_cloud(source.load_scan(i), self.config)
                        prep += clouds[i].seconds
                pairs = {}
                for i, j in window_pairs(w):
                    pairs[(i, j)] = register_pair(clouds[s + i], clouds[s + j], self.config)
                    on_pair(1)
                for i in [i for i in clouds if i < (starts[k + 1] if k + 1 < len(starts) else math.inf)]:
                    del clouds[i]
                yield k, pairs, prep

    def _run_dask(self, source: ScanSource, starts: list[int], w: int, on_pair) -> Iterator[tuple[int, dict, float]]:
        """Pairs as dask tasks, a few windows in flight so no worker waits at a window's end;
        each scan is prepared once, on one worker, and sent to the pairs that need it."""
        from distributed import as_completed

        client = self.client
        pairs_of_window = window_pairs(w)
        workers = max(1, len(client.scheduler_info(n_workers=-1).get("workers", {})))
        lookahead = max(2, math.ceil(workers / max(len(pairs_of_window), 1)) + 1)
        scans: dict[int, Future] = {}
        prep_secs: dict[int, Future] = {}
        results: dict[int, dict] = {}
        where: dict = {}
        pending = as_completed()
        submitted = 0

        def submit(k: int) -> None:
            s = starts[k]
            for i in range(s, s + w):
                if i not in scans:
                    scans[i] = client.submit(_prepare_task, source, i, self.config, pure=False)
                    prep_secs[i] = client.submit(_prepare_seconds, scans[i], pure=False)
            results[k] = {}
            for i, j in pairs_of_window:
                f = client.submit(_pair_task, scans[s + i], scans[s + j], self.config, pure=False)
                where[f.key] = (k, i, j)
                pending.add(f)

        while submitted < min(lookahead, len(starts)):
            submit(submitted)
            submitted += 1
        done = 0
        if not pairs_of_window:  # a one-scan drive
            yield 0, {}, float(prep_secs[0].result())
            return
        for f in pending:
            k, i, j = where.pop(f.key)
            results[k][(i, j)] = f.result()
            on_pair(1)
            while done < len(starts) and len(results.get(done, {})) == len(pairs_of_window):
                nxt = starts[done + 1] if done + 1 < len(starts) else math.inf
                finished = [i for i in scans if i < nxt]
                prep = sum(float(prep_secs[i].result()) for i in finished)
                for i in finished:  # no window still in flight needs these scans
                    del scans[i], prep_secs[i]
                yield done, results.pop(done), prep
                done += 1
                if submitted < len(starts):
                    submit(submitted)
                    submitted += 1
