"""Fixtures for the drive reader tests: one small simulated KITTI drive per session, which the
format tests rewrite as folders and bags and read back."""

from __future__ import annotations

from pathlib import Path

import pytest
from drives import simulated_root

#: The scans of :func:`sim_root`'s sequence 00 (the test modules' ``FRAMES``).
SIM_ROOT_FRAMES = 8


@pytest.fixture(scope="session")
def sim_root(tmp_path_factory) -> Path:
    """A KITTI root holding one simulated 8-scan drive, sequence 00 (seed 5)."""
    return simulated_root(tmp_path_factory, SIM_ROOT_FRAMES, seed=5)


@pytest.fixture(scope="session")
def kitti_seq(sim_root):
    """Sequence 00 of :func:`sim_root`, read by the KITTI reader."""
    from hapose.datasets import open_kitti

    (seq,) = open_kitti(sim_root, ["00"])
    return seq
