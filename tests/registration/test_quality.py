"""The per-scan quality table: each scan's row from the registration that carries the drive to it,
the valid scans mapped onto the sequence's frames, and the one-line summary's runs."""

from __future__ import annotations

import numpy as np

from hapose.registration.guesses import StepChoice
from hapose.registration.icp import PairResult, plane_information
from hapose.registration.quality import COLUMNS, ranges, scan_quality, sequence_quality, weak_scans, weakest_direction


def _step(i: int, fitness: float, normals: np.ndarray, accepted: bool = True, guess: str = "network") -> StepChoice:
    info = plane_information(np.zeros((len(normals), 3)), normals)
    return StepChoice(PairResult(i, i + 1, np.eye(4), np.eye(4), info, fitness, 0.1, len(normals), accepted, 0.0),
                      guess, (guess,))


def test_the_weakest_direction_of_a_corridor_is_along_it():
    # walls facing +-y and a floor facing z: nothing constrains x
    normals = np.array([[0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0]] * 10)
    w, v = weakest_direction(plane_information(np.zeros((30, 3)), normals))
    assert w < 1e-12 and abs(abs(v[0]) - 1) < 1e-12
    # every direction alike: 1/3 each
    w, _ = weakest_direction(plane_information(np.zeros((3, 3)), np.eye(3)))
    assert abs(w - 1 / 3) < 1e-12


def test_a_scan_row_describes_the_step_that_reaches_it():
    box = np.eye(3)
    corridor = np.array([[0, 1.0, 0], [0, 0, 1.0]])
    steps = [_step(0, 0.9, box), _step(1, 0.8, corridor), _step(2, 0.2, box, accepted=False, guess="identity")]
    q = scan_quality(steps, 4, weak_eigenvalue=0.01, loop_scans=[3])
    assert list(q) == list(COLUMNS)
    assert q["guess"].tolist() == ["origin", "network", "network", "identity"]
    assert q["registered"].tolist() == [1, 1, 1, 0]
    assert np.isnan(q["fitness"][0]) and q["fitness"][1:].tolist() == [0.9, 0.8, 0.2]
    assert q["weak"].tolist() == [0, 0, 1, 1]  # the corridor's free x, and the unregistered step
    assert q["loop"].tolist() == [0, 0, 0, 1]
    assert weak_scans(q) == [2, 3]


def test_the_valid_scans_land_on_their_frames():
    steps = [_step(i, 0.9, np.eye(3)) for i in range(3)]
    q = scan_quality(steps, 4, weak_eigenvalue=0.01, loop_scans=[2])
    valid = np.array([False, True, True, False, True, True])
    full = sequence_quality(q, valid, np.arange(10, 16))
    assert full["frame"].tolist() == list(range(10, 16))
    assert full["guess"].tolist() == ["none", "origin", "network", "none", "network", "network"]
    # the scans not read (missing, damaged) are weak and unregistered; the loop lands on frame 14
    assert full["weak"].tolist() == [1, 0, 0, 1, 0, 0] and full["registered"].tolist() == [0, 1, 1, 0, 1, 1]
    assert full["loop"].tolist() == [0, 0, 0, 0, 1, 0]
    assert np.isnan(full["fitness"][[0, 1, 3]]).all()


def test_ranges_are_runs_of_frames():
    assert ranges([340, 341, 342, 351, 7]) == "7, 340-342, 351"
    assert ranges([]) == ""
