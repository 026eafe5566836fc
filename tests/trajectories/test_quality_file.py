"""XX.quality.csv: a quality table written and read back as it was, a file that is not one refused."""

from __future__ import annotations

import numpy as np
import pytest

from hapose.errors import OutputError
from hapose.trajectories import quality_file_name, read_quality, write_quality


def test_a_quality_table_reads_back_as_written(tmp_path):
    columns = {
        "frame": np.array([0, 1, 2]),
        "guess": np.array(["origin", "network", "none"], dtype=object),
        "fitness": np.array([np.nan, 0.912345678, np.nan]),
        "weak": np.array([0, 0, 1]),
    }
    path = write_quality(tmp_path / quality_file_name("07"), columns)
    assert path.name == "07.quality.csv"
    assert path.read_text() == "frame,guess,fitness,weak\n0,origin,,0\n1,network,0.912346,0\n2,none,,1\n"
    back = read_quality(path)
    assert list(back) == list(columns)
    assert back["frame"].dtype == np.int64 and back["frame"].tolist() == [0, 1, 2]
    assert back["guess"].tolist() == ["origin", "network", "none"]
    assert np.isnan(back["fitness"][[0, 2]]).all() and back["fitness"][1] == pytest.approx(0.912346)
    assert back["weak"].tolist() == [0, 0, 1]


def test_columns_of_different_lengths_are_refused(tmp_path):
    with pytest.raises(ValueError, match=r"^quality columns of different lengths: \[1, 2\]$"):
        write_quality(tmp_path / "q.csv", {"frame": np.arange(2), "weak": np.zeros(1)})
    assert not (tmp_path / "q.csv").exists()


def test_a_file_that_is_not_a_quality_table_is_one_line(tmp_path):
    (tmp_path / "q.csv").write_text("a,b\n1,2\n")
    with pytest.raises(OutputError) as exc:
        read_quality(tmp_path / "q.csv")
    assert str(exc.value) == (f"{tmp_path / 'q.csv'} is not a quality table: expected a header with 'frame' "
                              "and rows of as many fields")
    with pytest.raises(OutputError, match="cannot be read"):
        read_quality(tmp_path / "none.csv")
