"""The text-line parsing drives and trajectories share (:mod:`hapose.datasets.text`): one error
line naming ``file:line`` and the rule."""

from __future__ import annotations

import numpy as np
import pytest

from hapose.datasets.text import non_finite, number_row, read_pose_rows, read_text_lines
from hapose.errors import DatasetNotFoundError, InvalidDatasetError


def test_lines_are_numbered_and_trailing_blank_lines_dropped(tmp_path):
    path = tmp_path / "times.txt"
    path.write_text("0.0\n\n0.1\n\n  \n")
    assert read_text_lines(path, "one timestamp (s) per scan") == [(1, "0.0"), (2, ""), (3, "0.1")]


def test_what_is_not_a_text_file_is_one_line(tmp_path):
    with pytest.raises(DatasetNotFoundError) as e:
        read_text_lines(tmp_path / "nope.txt", "one timestamp (s) per scan")
    assert str(e.value) == f"{tmp_path / 'nope.txt'} does not exist; expected one timestamp (s) per scan"
    with pytest.raises(InvalidDatasetError) as e:
        read_text_lines(tmp_path, "one timestamp (s) per scan")
    assert str(e.value) == f"{tmp_path} is a directory, not a file; expected one timestamp (s) per scan"
    (tmp_path / "bin.txt").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(InvalidDatasetError) as e:
        read_text_lines(tmp_path / "bin.txt", "poses")
    assert str(e.value) == f"{tmp_path / 'bin.txt'} is not a text file; expected poses"


def test_number_rows_name_the_line_and_the_non_finite_values(tmp_path):
    path = tmp_path / "poses.txt"
    assert number_row(path, 1, ["1", "2.5"], "rows hold 2") == [1.0, 2.5]
    with pytest.raises(InvalidDatasetError) as e:
        number_row(path, 3, ["1", "x"], "rows hold 2")
    assert str(e.value) == f"{path}:3 has a value that is not a number"
    with pytest.raises(InvalidDatasetError) as e:
        number_row(path, 4, ["nan", "inf", "nan"], "rows hold 3")
    assert str(e.value) == f"{path}:4 has non-finite values (nan, inf); rows hold 3 finite numbers"
    assert non_finite(["1", "-inf", "NaN"]) == "-inf, NaN"


def test_kitti_pose_rows(tmp_path):
    path = tmp_path / "00.txt"
    path.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 2 0 1 0 0 0 0 1 0\n")
    T = read_pose_rows(path, 2)
    assert T.shape == (2, 4, 4) and T[1, 0, 3] == 2.0 and np.array_equal(T[:, 3], [[0, 0, 0, 1]] * 2)
    with pytest.raises(InvalidDatasetError) as e:
        read_pose_rows(path, 3)
    assert str(e.value) == (f"{path} has 2 poses but the sequence holds 3 scans; a KITTI pose file needs one line "
                            "per scan")
    path.write_text("1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(InvalidDatasetError) as e:
        read_pose_rows(path, None)
    assert str(e.value) == f"{path}:1 has 11 numbers; KITTI pose files must have 12 entries per row"
    path.write_text("2 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(InvalidDatasetError) as e:
        read_pose_rows(path, None)
    assert str(e.value) == f"{path}:1 is not a rigid transform (rotation not orthonormal)"
