"""``--drive-format kitti`` (:mod:`hapose.datasets.formats.kitti`): a KITTI root is told by its
``sequences/`` folder and opened through the KITTI reader (tested in tests/datasets/test_kitti.py)."""

from __future__ import annotations

from hapose.datasets import KittiSequence, open_drive, open_kitti
from hapose.datasets.formats import kitti


def test_a_root_is_told_by_its_sequences_folder(tiny_kitti, tmp_path):
    assert kitti.detect(tiny_kitti)
    assert not kitti.detect(tmp_path) and not kitti.detect(tiny_kitti / "sequences" / "00" / "times.txt")


def test_opened_as_the_kitti_reader_opens_it(kitti_tree):
    root = kitti_tree("two")
    kitti_tree("two", seq="07")
    seqs = open_drive(root, format="kitti", sequences="07")
    assert [type(s) for s in seqs] == [KittiSequence] and [s.name for s in seqs] == ["07"]
    assert seqs[0].fingerprint == open_kitti(root, ["07"])[0].fingerprint
    assert [s.name for s in kitti.FORMAT.open(root)] == ["00", "07"]
