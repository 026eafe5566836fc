"""Synthetic drives for tests: poses built by chaining constant per-scan motions, and tiny KITTI
trees of random scans.

A plain module on the tests' ``pythonpath`` (pyproject.toml), imported as ``from drives import chain``
(a test module cannot import ``conftest``: there is one per test folder)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hapose.geometry import make_se3, rotation_about_axis


def chain(num_scans: int, step_m: float = 1.0, yaw_rad: float = 0.0) -> np.ndarray:
    """``(F, 4, 4)`` poses ``P_(i+1) = P_i @ S``, ``S`` = forward ``step_m`` along camera z, then a
    turn of ``yaw_rad`` about camera y (KITTI camera 0: x right, y down, z forward)."""
    S = make_se3(rotation_about_axis(np.array([0.0, 1.0, 0.0]), np.array(yaw_rad)), np.array([0.0, 0.0, step_m]))
    poses = [np.eye(4)]
    for _ in range(num_scans - 1):
        poses.append(poses[-1] @ S)
    return np.stack(poses)


def random_se3(rng: np.random.Generator, scale: float = 10.0) -> np.ndarray:
    axis = rng.normal(size=3)
    return make_se3(rotation_about_axis(axis, np.array(rng.uniform(-np.pi, np.pi))), rng.normal(size=3) * scale)


TR = np.array(
    [
        [4.276802385584e-04, -9.999672484946e-01, -8.084491683471e-03, -1.198459927713e-02],
        [-7.210626507497e-03, 8.081198471645e-03, -9.999413164504e-01, -5.403984729748e-02],
        [9.999738645903e-01, 4.859485810390e-04, -7.206933692422e-03, -2.921968648686e-01],
    ]
)


def simulated_root(tmp_path_factory, num_frames: int, seed: int) -> Path:
    """A KITTI root holding one simulated drive, sequence 00 (``hapose simulate``'s output)."""
    from hapose.datasets.sim import simulate_sequence

    root = tmp_path_factory.mktemp("sim") / "kitti"
    simulate_sequence(root, "00", num_frames=num_frames, seed=seed)
    return root


def write_kitti_tree(
    root: Path,
    seq: str = "00",
    num_scans: int = 3,
    points_per_scan: int = 500,
    with_gt: bool = True,
    seed: int = 0,
) -> Path:
    """Write a tiny, valid KITTI odometry tree of random scans; returns the root."""
    rng = np.random.default_rng(seed)
    seq_dir = root / "sequences" / seq
    (seq_dir / "velodyne").mkdir(parents=True, exist_ok=True)
    for i in range(num_scans):
        pts = rng.uniform([-20, -20, -2, 0], [20, 20, 3, 1], size=(points_per_scan, 4)).astype(np.float32)
        pts.tofile(seq_dir / "velodyne" / f"{i:06d}.bin")
    P = "7.188560e+02 0.0 6.071928e+02 0.0 0.0 7.188560e+02 1.852157e+02 0.0 0.0 0.0 1.0 0.0"
    lines = [f"P{k}: {P}" for k in range(4)] + ["Tr: " + " ".join(f"{v:.12e}" for v in TR.ravel())]
    (seq_dir / "calib.txt").write_text("\n".join(lines) + "\n")
    (seq_dir / "times.txt").write_text("".join(f"{0.1 * i:.6e}\n" for i in range(num_scans)))
    if with_gt:
        (root / "poses").mkdir(exist_ok=True)
        rows = []
        for i in range(num_scans):
            T = np.eye(4)[:3]
            T = T.copy()
            T[2, 3] = 0.8 * i  # camera z is forward
            rows.append(" ".join(f"{v:.9e}" for v in T.ravel()))
        (root / "poses" / f"{seq}.txt").write_text("\n".join(rows) + "\n")
    return root


#: A tiny network's model section over the cpu preset: 32 points, one EdgeConv layer, attention
#: of width 16 (the preset's extensions stay on).
TINY_MODEL = {"sampling": {"num_points": 32},
              "encoder": {"k": 6, "normal_lift": [8, 8], "channels": [16], "embed_dim": 16},
              "attention": {"point_layers": 1, "point_ff": 32, "scan_layers": 1, "scan_ff": 32},
              "decoder": {"hidden": [16, 16]}}


def train_tiny_checkpoint(store: Path, run_dir: Path, window: int) -> Path:
    """Train :data:`TINY_MODEL` (windows of ``window``) for 2 steps on ``store``; its last.pt."""
    from hapose.pipelines.train import load_run_config, run_train

    train = {"steps": 2, "batch_size": 2, "num_workers": 0}
    cfg = load_run_config("cpu", overrides={"model": {**TINY_MODEL, "window": window}, "train": train})
    run_train(store, run_dir, cfg, progress=False)
    return run_dir / "checkpoints" / "last.pt"


def tiny_run_yaml(**train) -> str:
    """A ``--config`` file's text: :data:`TINY_MODEL` on windows of 4 and these ``train`` options
    (the ``train`` section last, so a test may append more of its lines)."""
    import yaml

    return yaml.safe_dump({"model": {**TINY_MODEL, "window": 4}, "train": train}, sort_keys=False)


def write_tiny_store(location: Path, sequences=("00", "01"), num_scans: int = 8, rows: int = 48) -> Path:
    """A complete store without KITTI or preprocessing: ``sequences``, each ``num_scans`` scans of
    ``rows`` random points (xyz, unit normals, reflectance) driving 0.5 m a scan along x; enough
    for a few training steps of a tiny network."""
    from hapose.preprocess import PreprocessConfig, ScanResult
    from hapose.store import SequenceMeta, StoreWriter, write_shard
    from hapose.store.schema import shard_bounds

    per_shard = 4
    cfg = PreprocessConfig.model_validate({"padding": {"max_points": rows, "min_points": 32},
                                           "store": {"scans_per_shard": per_shard}})
    rng = np.random.default_rng(0)
    with StoreWriter(location, cfg) as writer:
        for name in sequences:
            poses = np.tile(np.eye(4), (num_scans, 1, 1))
            poses[:, 0, 3] = 0.5 * np.arange(num_scans)
            meta = SequenceMeta(name=name, frame_ids=np.arange(num_scans), timestamps=0.1 * np.arange(num_scans),
                                T_cam0_velo=np.eye(4), poses_velo=poses, source_fingerprint=f"sha256:{name}")
            for k in writer.plan_sequence(meta):
                results = []
                for _ in range(*shard_bounds(k, num_scans, per_shard)):
                    points = rng.normal(size=(rows, 7)).astype(np.float32) * 5
                    points[:, 3:6] /= np.linalg.norm(points[:, 3:6], axis=1, keepdims=True)
                    points[:, 6] = rng.uniform(0, 1, rows)
                    results.append(ScanResult(points=points, num_points=rows, ground_plane=np.full(4, np.nan)))
                write_shard(str(location), name, k, per_shard, num_scans, results)
            writer.finish_sequence(name)
    return location
