"""``hapose predict``: whole-drive batch prediction from a store and a checkpoint.

Windows of W scans slide over each sequence with stride S and run through the network in batches;
their outputs (poses of the window's scans in its first scan's frame) are stitched into one
trajectory per sequence:

* ``chain`` (default): every window is anchored at its first scan, whose pose an earlier window
  gave; with S = W - 1 consecutive windows share exactly that scan.
* ``graph``: all windows' estimates of all scan pairs become edges of one pose graph
  (Open3D ``global_optimization``), so overlapping windows (S < W - 1) are fused rather than
  overwritten.

``benchmarks/predict.py`` measures the drift of both on whole simulated drives (docs/prediction.md
gives the figures and the reason for the default).

Each scan is read once and its M points are sampled with a seed of (seed, scan index), so a scan
looks the same in every window that holds it. Scans missing from the store (skipped as broken)
are left out of the windows and their poses interpolated between their neighbours in time.
Trajectories go to ``OUT_DIR/XX.txt`` in KITTI format (camera-0 frame through the store's
``T_cam0_velo``, identity first), written atomically, with ``OUT_DIR/run.json``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

import hapose
from hapose.errors import ConfigError, HaposeError
from hapose.geometry import inverse
from hapose.trajectories.stitch import (
    interpolate_missing,
    stitch_chain,
    velo_to_kitti_camera,
    window_starts,
)

logger = logging.getLogger(__name__)

Stitch = Literal["chain", "graph"]


@dataclass
class PredictReport:
    """What a prediction run wrote and how fast."""

    out_dir: Path
    sequences: dict[str, dict] = field(default_factory=dict)
    seconds: float = 0.0
    scans: int = 0

    @property
    def scans_per_second(self) -> float:
        return self.scans / self.seconds if self.seconds else 0.0


def stitch_graph(num_scans: int, starts: list[int], window_poses: list[np.ndarray], *, iterations: int = 100) -> np.ndarray:
    """Fuse all windows' pair estimates in one pose graph (Open3D, Levenberg-Marquardt).

    Every window contributes an edge for each pair (i, j) of its scans with the estimated
    ``T_i_j``; the chained trajectory is the initial guess; scan 0 is fixed.
    """
    import open3d as o3d

    init = stitch_chain(num_scans, starts, window_poses)
    graph = o3d.pipelines.registration.PoseGraph()
    for k in range(num_scans):
        graph.nodes.append(o3d.pipelines.registration.PoseGraphNode(init[k]))
    info = np.eye(6)
    for s, P in zip(starts, window_poses):
        for a in range(len(P)):
            for b in range(a + 1, len(P)):
                # Open3D's edge maps the source node (s + b) into the target node (s + a).
                T_a_b = inverse(P[a]) @ P[b]
                graph.edges.append(
                    o3d.pipelines.registration.PoseGraphEdge(s + b, s + a, T_a_b, info, uncertain=False)
                )
    option = o3d.pipelines.registration.GlobalOptimizationOption(
        max_correspondence_distance=1.0, edge_prune_threshold=1.0, reference_node=0
    )
    criteria = o3d.pipelines.registration.GlobalOptimizationConvergenceCriteria()
    criteria.max_iteration = iterations
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        o3d.pipelines.registration.global_optimization(
            graph, o3d.pipelines.registration.GlobalOptimizationLevenbergMarquardt(), criteria, option
        )
    T = np.stack([np.asarray(n.pose) for n in graph.nodes])
    return inverse(T[0]) @ T


def assemble_trajectory(
    window_poses: list[np.ndarray],
    starts: list[int],
    valid: np.ndarray,
    timestamps: np.ndarray,
    T_cam0_velo: np.ndarray,
    stitch: Stitch = "chain",
) -> np.ndarray:
    """Window outputs -> the KITTI-format trajectory of a whole sequence.

    Args:
        window_poses: per window ``(w, 4, 4)`` LiDAR poses ``T_first_k`` of its scans.
        starts: window starts, as indices into the valid scans.
        valid: ``(F,)`` which scans of the sequence took part (False: missing, interpolated).
        timestamps: ``(F,)`` seconds.
        T_cam0_velo: the extrinsic.
        stitch: ``chain`` or ``graph``.

    Returns:
        ``(F, 4, 4)`` ``T_cam0_0_cam0_i = T_cam0_velo @ T_velo0_veloi @ inv(T_cam0_velo)``, the
        first exactly the identity.
    """
    n_valid = int(valid.sum())
    fuse = stitch_chain if stitch == "chain" else stitch_graph
    T_velo = np.full((len(valid), 4, 4), np.nan)
    T_velo[valid] = fuse(n_valid, starts, window_poses)
    T_velo = interpolate_missing(T_velo, valid, timestamps)
    return velo_to_kitti_camera(T_velo, T_cam0_velo)


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return "sha256:" + h.hexdigest()


def load_model(ckpt: dict, device: str = "cpu"):
    """The network of a loaded checkpoint, weights in place (the moving average when the run kept
    one), in eval mode."""
    from hapose.model.config import ModelConfig
    from hapose.pipelines.train import build_model

    model = build_model(ModelConfig.model_validate(ckpt["config"]["model"])).to(device)
    model.load_state_dict(inference_weights(ckpt))
    return model.eval()


def inference_weights(ckpt: dict) -> dict:
    """The state dict to predict with: the EMA weights when the run kept them, else the raw ones."""
    ema = ckpt.get("ema")
    if not ema:
        return ckpt["model"]
    # AveragedModel keeps the network under "module." plus its own update counter.
    return {k[len("module."):]: v for k, v in ema.items() if k.startswith("module.")}


class _ScanReader:
    """Map-style dataset: scan i of a sequence -> its M sampled points ``(M, C)``."""

    def __init__(self, location: str, name: str, indices: np.ndarray, num_points: int, channels: int, seed: int,
                 sample_range: float | None = None, sampling: str = "random", sampling_pool: int = 4,
                 sampling_voxel: float = 3.0, lead: int = 0):
        self.location, self.name, self.indices = location, name, indices
        self.lead = lead
        self.num_points, self.channels, self.seed, self.sample_range = num_points, channels, seed, sample_range
        self.sampling, self.sampling_pool, self.sampling_voxel = sampling, sampling_pool, sampling_voxel
        self._group = None

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, k: int) -> np.ndarray:
        from hapose.pipelines.windows import sample_points
        from hapose.store import PoseStore

        if self._group is None:
            self._group = PoseStore(self.location).root[self.name]
        i = int(self.indices[k])
        n = int(self._group["num_points"][i])
        scan = np.asarray(self._group["points"][i, :n, : self.channels])
        return sample_points(scan, self.num_points, np.random.default_rng([self.seed, i]), self.sample_range,
                             self.sampling, self.sampling_pool, self.sampling_voxel, self.lead).astype(np.float32)


def predict_windows(model, points: np.ndarray, window: int, stride: int, batch_size: int = 16, device: str = "cpu", on_scans=None):
    """Run the network over windows of a sequence's sampled scans.

    Args:
        model: the network, in eval mode.
        points: ``(F, M, C)`` sampled points of the sequence's scans, in order.
        window, stride: W and S (clipped to the sequence).
        on_scans: optional ``callback(n)`` with the number of scans newly covered after a batch.

    Returns:
        ``(starts, window_poses)``: window starts and per window ``(w, 4, 4)`` float64 poses.
    """
    import torch

    F = len(points)
    w = min(window, F)
    starts = window_starts(F, w, min(stride, w - 1))
    outputs: list[np.ndarray] = []
    covered = 0
    with torch.no_grad():
        for b in range(0, len(starts), batch_size):
            chunk = starts[b : b + batch_size]
            batch = torch.from_numpy(np.stack([points[s : s + w] for s in chunk])).to(device)
            outputs.extend(model(batch).float().cpu().numpy().astype(np.float64))
            if on_scans is not None:
                on_scans(chunk[-1] + w - covered)
            covered = chunk[-1] + w
    return starts, outputs


def read_sampled_scans(location: str, name: str, indices: np.ndarray, num_points: int, channels: int,
                       seed: int = 0, num_workers: int = 2, progress: bool = False,
                       sample_range: float | None = None, sampling: str = "random", sampling_pool: int = 4,
                       sampling_voxel: float = 3.0, lead: int = 0) -> np.ndarray:
    """``(len(indices), M, C)`` float32: each scan's M points sampled with seed (seed, scan index),
    within ``sample_range`` of the sensor when given, by ``sampling`` (with ``sampling_pool`` and
    ``sampling_voxel``, the first ``lead`` a sample of their own; :func:`hapose.pipelines.windows.sample_scans`)."""
    from torch.utils.data import DataLoader
    from tqdm.auto import tqdm

    reader = _ScanReader(location, name, indices, num_points, channels, seed, sample_range, sampling, sampling_pool,
                         sampling_voxel, lead)
    loader = DataLoader(reader, batch_size=64, num_workers=num_workers, collate_fn=np.stack)
    return np.concatenate(list(tqdm(loader, desc=f"read {name}", unit="batch", disable=not progress, leave=False)))


def run_predict(
    store_location: str | Path,
    checkpoint: str | Path,
    out_dir: str | Path,
    *,
    sequences: list[str] | str | None = None,
    window: int | None = None,
    stride: int | None = None,
    batch_size: int = 16,
    device: str = "auto",
    stitch: Stitch = "chain",
    num_workers: int = 2,
    seed: int = 0,
    progress: bool = True,
) -> PredictReport:
    """Predict whole-sequence trajectories; see the module docstring.

    Args:
        store_location: a store written by ``hapose preprocess``.
        checkpoint: a checkpoint written by ``hapose train``.
        out_dir: where ``XX.txt`` and ``run.json`` go.
        sequences: names or a selection (``"00,07"``); default every complete sequence.
        window: W, at most the training window (default: the training window).
        stride: S between window starts, 1 to W - 1 (default W - 1: one shared scan).
        batch_size: windows per forward pass.
        device: ``auto``, ``cpu`` or ``cuda``.
        stitch: ``chain`` or ``graph``.
        num_workers: DataLoader workers reading scans.
        seed: the point-sampling seed.
    """
    from tqdm.auto import tqdm

    from hapose.datasets.kitti import parse_sequences
    from hapose.model.config import ModelConfig
    from hapose.pipelines.train import load_checkpoint, resolve_device
    from hapose.pipelines.windows import sampling_kwargs
    from hapose.store import PoseStore
    from hapose.trajectories import write_kitti_poses, write_text_atomic

    store = PoseStore(store_location)
    dev = resolve_device(device)
    ckpt_path = Path(checkpoint)
    ckpt = load_checkpoint(ckpt_path, dev)
    mcfg = ModelConfig.model_validate(ckpt["config"]["model"])
    W = window or mcfg.window
    if not 2 <= W <= mcfg.window:
        raise ConfigError(f"--window {W}: the checkpoint was trained on windows of {mcfg.window}; use 2 to {mcfg.window}")
    S = stride or W - 1
    if not 1 <= S <= W - 1:
        raise ConfigError(f"--stride {S}: consecutive windows must share a scan; use 1 to {W - 1} for windows of {W}")
    if stitch not in ("chain", "graph"):
        raise ConfigError(f"--stitch {stitch!r}: expected chain or graph")
    names = parse_sequences(sequences) if isinstance(sequences, str) else sequences
    names = names or store.complete_sequences
    for name in names:
        store.sequence(name)  # raises naming what the store holds
    model = load_model(ckpt, dev)

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report = PredictReport(out_dir=out)
    t_all = time.perf_counter()
    for name in names:
        seq = store.sequence(name)
        t0 = time.perf_counter()
        valid = seq.array("scan_ok").astype(bool)
        indices = np.flatnonzero(valid)
        if len(indices) < 2:
            raise HaposeError(f"sequence {name} in {store_location} has {len(indices)} valid scans; prediction needs at least 2")
        pts = read_sampled_scans(str(store_location), name, indices, mcfg.sampled_points, mcfg.in_channels,
                                 seed, num_workers, progress, **sampling_kwargs(mcfg))
        t_read = time.perf_counter() - t0
        bar = tqdm(total=len(indices), desc=f"predict {name}", unit="scan", disable=not progress)
        t1 = time.perf_counter()
        starts, outputs = predict_windows(model, pts, W, S, batch_size, dev, on_scans=bar.update)
        bar.close()
        t_infer = time.perf_counter() - t1
        T_cam = assemble_trajectory(outputs, starts, valid, seq.array("timestamps"), seq.T_cam0_velo, stitch)
        write_kitti_poses(out / f"{name}.txt", T_cam)
        seconds = time.perf_counter() - t0
        report.sequences[name] = {
            "num_scans": int(len(valid)),
            "windows": len(starts),
            "missing_frames": [int(f) for f in seq.array("frame_ids")[~valid]],
            "seconds": seconds,
            "read_seconds": t_read,
            "inference_seconds": t_infer,
            "seconds_per_window": t_infer / len(starts),
            "scans_per_second": len(valid) / seconds,
        }
        report.scans += int(len(valid))
    report.seconds = time.perf_counter() - t_all
    write_text_atomic(
        out / "run.json",
        json.dumps({
            "hapose_version": hapose.__version__,
            "method": "hapose",
            "checkpoint": str(ckpt_path),
            "checkpoint_sha256": file_sha256(ckpt_path),
            "checkpoint_step": int(ckpt["step"]),
            "store": str(store_location),
            "store_fingerprint": store.fingerprint,
            "trained_on_store": ckpt["store_fingerprint"],
            "parameters": {"window": W, "stride": S, "batch_size": batch_size, "device": dev, "stitch": stitch,
                           "num_points": mcfg.num_points, "sampled_points": mcfg.sampled_points,
                           **sampling_kwargs(mcfg), "seed": seed},
            "sequences": report.sequences,
            "seconds": report.seconds,
            "scans_per_second": report.scans_per_second,
            "frame": "KITTI camera 0: T_cam0_0_cam0_i = T_cam0_velo @ T_velo0_veloi @ inv(T_cam0_velo)",
        }, indent=2),
    )
    return report
