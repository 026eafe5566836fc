"""docs/scale-out.md gives exactly the commands the cluster tests run (tests/cluster.py)."""

from __future__ import annotations

import re
from pathlib import Path

from cluster import baseline_args, preprocess_args, scheduler_command, worker_command

DOC = Path(__file__).resolve().parents[2] / "docs" / "scale-out.md"


def _section(title: str) -> str:
    text = DOC.read_text()
    start = text.index(f"\n## {title}\n")
    end = text.find("\n## ", start + 1)
    return text[start:] if end < 0 else text[start:end]


def test_dask_cluster_commands_are_the_tested_ones():
    (block,) = re.findall(r"```bash\n(.*?)```", _section("Preprocessing on a dask cluster"), flags=re.S)
    lines = [line.split("  #")[0].rstrip() for line in block.splitlines()]
    assert lines == [
        " ".join(scheduler_command("scheduler.json")) + " &",
        " ".join(worker_command("scheduler.json", "worker-0")) + " &",
        " ".join(worker_command("scheduler.json", "worker-1")) + " &",
        """ADDRESS=$(python -c "import json; print(json.load(open('scheduler.json'))['address'])")""",
        """python -c "from distributed import Client; Client('$ADDRESS').wait_for_workers(2)\"""",
        " ".join(["hapose", *preprocess_args("/data/kitti", "/data/store.zarr"), "--scheduler", "$ADDRESS"]),
        " ".join(["hapose", *baseline_args("/data/kitti", "runs/mw"), "--scheduler", "$ADDRESS"]),
    ]
