"""DataLoader workers end with the loop that reads them, also when it raises or stops early: an
abandoned iterator would otherwise live on, workers and queues, inside the error's traceback."""

from __future__ import annotations

import multiprocessing
import shutil

import numpy as np
import pytest

from hapose.errors import DamagedScanError
from hapose.pipelines.loading import loader_batches


@pytest.fixture
def new_children():
    """The processes started since the test began (a session's dask cluster is left out)."""
    before = set(multiprocessing.active_children())
    return lambda: set(multiprocessing.active_children()) - before


class _Squares:
    def __len__(self) -> int:
        return 400

    def __getitem__(self, k: int) -> int:
        return k * k


def test_workers_stop_when_the_loop_breaks_off(new_children):
    from torch.utils.data import DataLoader

    loader = DataLoader(_Squares(), batch_size=4, num_workers=2, collate_fn=list, prefetch_factor=4)
    with loader_batches(loader) as batches:
        first = [next(batches) for _ in range(3)]
        assert len(new_children()) == 2
    assert first == [[0, 1, 4, 9], [16, 25, 36, 49], [64, 81, 100, 121]]
    assert new_children() == set()


def test_workers_stop_when_the_loop_raises_while_its_iterator_is_still_held(new_children):
    from torch.utils.data import DataLoader

    loader = DataLoader(_Squares(), batch_size=4, num_workers=2, collate_fn=list)
    held = []
    with pytest.raises(ValueError, match="^batch 2$"):
        with loader_batches(loader) as batches:
            held.append(batches)  # as a traceback holds it
            for k, _ in enumerate(batches):
                if k == 2:
                    raise ValueError("batch 2")
    assert new_children() == set()


@pytest.mark.kitti
def test_a_damaged_scan_leaves_no_reader_process(sample_store, tmp_path, new_children):
    from hapose.model import ModelConfig, ScanSampler
    from hapose.pipelines.predict import read_sequence
    from hapose.store import PoseStore

    store = tmp_path / "damaged.zarr"
    shutil.copytree(sample_store, store)
    (store / "03" / "points" / "c" / "1" / "0" / "0").unlink()  # scans 4-7
    sampler = ScanSampler(ModelConfig.model_validate({"sampling": {"num_points": 64}}))
    with pytest.raises(DamagedScanError) as exc:
        read_sequence(PoseStore(store).sequence("03"), np.arange(10), sampler, num_workers=2)
    assert exc.value.index == 4
    assert new_children() == set()


class _FailsAt:
    """Items whose item ``k`` is a worker's carried failure."""

    def __init__(self, k: int):
        self.k = k

    def __len__(self) -> int:
        return 400

    def __getitem__(self, k: int):
        from hapose.errors import HaposeError
        from hapose.pipelines.train.data import WorkerFailure

        return WorkerFailure(HaposeError(f"scan {k} is damaged")) if k == self.k else k


def test_training_batches_stop_their_workers_on_a_carried_failure_and_on_close(new_children):
    from torch.utils.data import DataLoader

    from hapose.errors import HaposeError
    from hapose.pipelines.train.data import raise_worker_failures

    def first_item(items):
        return items[0]

    failing = raise_worker_failures(DataLoader(_FailsAt(5), batch_size=1, num_workers=2, collate_fn=first_item))
    got = []
    with pytest.raises(HaposeError, match="^scan 5 is damaged$"):
        for item in failing:
            got.append(item)
    assert got == [0, 1, 2, 3, 4]
    assert new_children() == set()

    stopped = raise_worker_failures(DataLoader(_FailsAt(-1), batch_size=1, num_workers=2, collate_fn=first_item))
    assert [next(stopped) for _ in range(3)] == [0, 1, 2]
    assert len(new_children()) == 2
    stopped.close()  # what the trainer does when it stops
    assert new_children() == set()
