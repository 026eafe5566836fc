"""Fixtures for the simulator tests: one 30-scan simulated drive per session."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

# Seed 28 drives 2 s straight at about 10 m/s, brakes and turns right into the next street within
# the 30 scans, so one short drive has both a straight and a turning stretch.
SIM_SEED = 28
SIM_FRAMES = 30


@dataclass(frozen=True)
class SimDrive:
    root: Path
    result: object  # hapose.datasets.sim.SimulatedSequence


@pytest.fixture(scope="session")
def sim_drive(tmp_path_factory) -> SimDrive:
    """A 30-scan simulated KITTI drive (sequence 00, seed 28) written once per session."""
    from hapose.datasets.sim import simulate_drive

    root = tmp_path_factory.mktemp("sim") / "kitti"
    (result,) = simulate_drive(root, "00", SIM_FRAMES, SIM_SEED, progress=False)
    return SimDrive(root=root, result=result)
