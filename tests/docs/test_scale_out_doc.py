"""docs/scale-out.md gives exactly the commands the cluster tests run (tests/cluster.py)."""

from __future__ import annotations

from cluster import baseline_args, preprocess_args, scheduler_command, worker_command
from doctext import bash_lines, section


def test_dask_cluster_commands_are_the_tested_ones():
    lines = bash_lines(section("scale-out.md", "Preprocessing on a dask cluster"))
    assert lines == [
        " ".join(scheduler_command("scheduler.json")) + " &",
        " ".join(worker_command("scheduler.json", "worker-0")) + " &",
        " ".join(worker_command("scheduler.json", "worker-1")) + " &",
        """ADDRESS=$(python -c "import json; print(json.load(open('scheduler.json'))['address'])")""",
        """python -c "from distributed import Client; Client('$ADDRESS').wait_for_workers(2)\"""",
        " ".join(["hapose", *preprocess_args("/data/kitti", "/data/store.zarr"), "--scheduler", "$ADDRESS"]),
        " ".join(["hapose", *baseline_args("/data/kitti", "runs/mw"), "--scheduler", "$ADDRESS"]),
    ]
