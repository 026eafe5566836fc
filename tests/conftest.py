"""Shared fixtures: the real KITTI sample (skipped when absent), tiny synthetic KITTI trees and a
dask cluster reused by the tests that need one."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from drives import write_kitti_tree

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
