"""Tiny synthetic stores, written as ``hapose preprocess`` writes them (plan, shard tasks, finish),
for the tests of the store's modules."""

from __future__ import annotations

import numpy as np

from hapose.preprocess import PreprocessConfig, ScanResult
from hapose.store import SequenceMeta, StoreWriter, write_shard
from hapose.store.schema import shard_bounds

#: What a damaged sequence's error says to do, for a store of a config that is no preset.
REBUILD = (
    "rebuild it with 'hapose preprocess KITTI_ROOT {store} --sequences {seq} --overwrite --config CONFIG', CONFIG "
    "holding the store's preprocess_config ('hapose inspect {store} --json' shows it)"
)


def tiny_config(P=16, S=3, codec="zstd") -> PreprocessConfig:
    return PreprocessConfig.model_validate(
        {"padding": {"max_points": P}, "store": {"scans_per_shard": S, "codec": codec}}
    )


def meta(F=7, name="00", gt=True):
    poses = np.tile(np.eye(4), (F, 1, 1))
    poses[:, 0, 3] = np.arange(F) * 0.8
    return SequenceMeta(
        name=name,
        frame_ids=np.arange(F, dtype=np.int64) + 100,
        timestamps=np.arange(F) * 0.1,
        T_cam0_velo=np.eye(4),
        poses_velo=poses if gt else None,
        source_fingerprint="sha256:src",
    )


def fake_result(rng, P, n):
    pts = np.zeros((P, 7), np.float32)
    pts[:n] = rng.normal(size=(n, 7))
    return ScanResult(points=pts, num_points=n, ground_plane=np.array([0, 0, 1, 1.7]))


def fill(location, cfg, m, rng, skip=()):
    w = StoreWriter(location, cfg)
    pending = w.plan_sequence(m)
    results = {}
    for k in pending:
        a, b = shard_bounds(k, m.num_scans, cfg.store.scans_per_shard)
        rs = [
            None
            if i in skip
            else fake_result(rng, cfg.padding.max_points, int(rng.integers(0, cfg.padding.max_points + 1)))
            for i in range(a, b)
        ]
        results.update(zip(range(a, b), rs))
        write_shard(str(location), m.name, k, cfg.store.scans_per_shard, m.num_scans, rs)
    w.finish_sequence(m.name)
    return results

