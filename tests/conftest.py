"""Shared fixtures: the real KITTI sample (skipped when absent), tiny synthetic KITTI trees and a
dask cluster reused by the tests that need one."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


def _shared(env: str, default: str) -> Path:
    return Path(os.environ.get(env, REPO / default)).resolve()


KITTI_SAMPLE = _shared("HAPOSE_KITTI_SAMPLE", "../shared/kitti")
KITTI_BAD = _shared("HAPOSE_KITTI_BAD", "../shared/kitti_bad")


@pytest.fixture(scope="session")
def kitti_sample() -> Path:
    """The real KITTI sample (seq 00 frames 0-10; 03, 05, 07 frames 0-9)."""
    if not (KITTI_SAMPLE / "sequences").is_dir():
        pytest.skip(f"real KITTI sample not found at {KITTI_SAMPLE} (set HAPOSE_KITTI_SAMPLE)")
    return KITTI_SAMPLE


@pytest.fixture(scope="session")
def kitti_bad() -> Path:
    """Real broken KITTI inputs (corrupt_scan/, calib_without_tr/)."""
    if not (KITTI_BAD / "corrupt_scan").is_dir():
        pytest.skip(f"broken KITTI inputs not found at {KITTI_BAD} (set HAPOSE_KITTI_BAD)")
    return KITTI_BAD


TR = np.array(
    [
        [4.276802385584e-04, -9.999672484946e-01, -8.084491683471e-03, -1.198459927713e-02],
        [-7.210626507497e-03, 8.081198471645e-03, -9.999413164504e-01, -5.403984729748e-02],
        [9.999738645903e-01, 4.859485810390e-04, -7.206933692422e-03, -2.921968648686e-01],
    ]
)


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


@pytest.fixture
def tiny_kitti(tmp_path: Path) -> Path:
    return write_kitti_tree(tmp_path / "kitti")


@pytest.fixture
def kitti_tree(tmp_path: Path):
    """A factory of tiny KITTI trees under tmp_path: ``kitti_tree("name", num_scans=6)`` -> root
    (the arguments of :func:`write_kitti_tree`)."""
    return lambda name="kitti", **kwargs: write_kitti_tree(tmp_path / name, **kwargs)


@pytest.fixture(scope="session")
def dask_client():
    """A two-worker local dask cluster shared by the tests that run the parallel pipeline."""
    from hapose.pipelines.preprocess import dask_client as make_client

    with make_client(workers=2) as client:
        yield client


@pytest.fixture(scope="session")
def sample_store(kitti_sample, dask_client, tmp_path_factory) -> Path:
    """The real KITTI sample (4 sequences, 41 scans) preprocessed with the fast preset."""
    from hapose.pipelines.preprocess import run_preprocess
    from hapose.preprocess import load_preprocess_config

    loc = tmp_path_factory.mktemp("sample-store") / "store.zarr"
    run_preprocess(kitti_sample, loc, config=load_preprocess_config("fast"), client=dask_client, progress=False)
    return loc


@pytest.fixture
def umask_027():
    """The test runs under umask 027 (files 0640, not the 0644 of the usual 022), then the old
    umask is back."""
    old = os.umask(0o027)
    try:
        yield 0o640
    finally:
        os.umask(old)
