"""Training in several processes (torch.distributed, gloo on CPU): ``hapose train --nproc 2``
matches one process on the same global batch, resumes with another number of processes, and
ends with one line when a rank fails. On a tiny synthetic store (no KITTI)."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from drives import tiny_run_yaml, write_tiny_store
from typer.testing import CliRunner

from hapose.cli.app import app
from hapose.errors import ConfigError, DamagedScanError
from hapose.model import read_checkpoint
from hapose.pipelines.train import WindowDataset, load_run_config
from hapose.pipelines.train.distributed import StepSampler, local_batch_size

runner = CliRunner()
REPO = Path(__file__).resolve().parents[3]

#: 4 steps of 4 windows (2 a process with --nproc 2), validation and checkpoints every 2.
TRAIN = {"steps": 4, "batch_size": 4, "num_workers": 0, "log_every": 1, "val_every": 2, "checkpoint_every": 2,
         "val_sequences": ["02"], "val_windows": 2, "warmup_steps": 1}
#: Weights of 2 processes against 1 after the same steps (max abs difference). Each process
#: averages the gradient over its 2 windows and gloo adds the two means, where one process sums over
#: the 4 windows in another order: the float32 sums differ in the last bits (about 1e-7 relative), and
#: Adam, whose first steps move every weight by about lr = 1e-3 whatever its gradient's size, carries
#: the differences of the smallest gradients to about 1e-6 after 4 steps (measured: 1.6e-6). 2e-5 is
#: a margin over that, and 2 % of one step's move: a wrong share of a batch moves weights by ~1e-3.
ATOL = 2e-5


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The store (00 and 01 to train on, 02 to validate) and the run's --config file."""
    root = tmp_path_factory.mktemp("dist")
    store = write_tiny_store(root / "store.zarr", sequences=("00", "01", "02"))
    (root / "tiny.yaml").write_text(tiny_run_yaml(**TRAIN))
    return store, root / "tiny.yaml"


#: The commands of the tests below, as docs/scale-out.md gives them ("hapose" and "torchrun" first).
def two_processes(store, run, config) -> list[str]:
    return ["hapose", "train", str(store), str(run), "--config", str(config), "--nproc", "2", "--quiet",
            "--tensorboard"]


def one_process(store, run, config, *flags: str) -> list[str]:
    return ["hapose", "train", str(store), str(run), "--config", str(config), *flags, "--quiet"]


def under_torchrun(store, run, config) -> list[str]:
    return ["torchrun", "--standalone", "--nproc_per_node", "2", "-m",
            *one_process(store, run, config, "--resume")]


def run(command: list[str], timeout: int = 180) -> subprocess.CompletedProcess:
    """``command`` in a process of its own, ``hapose`` as ``python -m hapose`` and ``torchrun`` as
    ``python -m torch.distributed.run`` of this interpreter."""
    launch = {"hapose": ["-m", "hapose"], "torchrun": ["-m", "torch.distributed.run"]}[command[0]]
    return subprocess.run([sys.executable, *launch, *map(str, command[1:])], capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, "PYTHONPATH": str(REPO)}, cwd=REPO)


def in_process(command: list[str]):
    """``hapose ...`` through CliRunner, in this process."""
    assert command[0] == "hapose"
    r = runner.invoke(app, command[1:], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    return r


def events(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def assert_weights_close(a: dict, b: dict, atol: float = ATOL) -> float:
    assert list(a) == list(b)
    diff = max(float((a[k] - b[k]).abs().max()) for k in a)
    assert diff <= atol, diff
    return diff


def test_each_rank_draws_its_part_of_every_global_batch():
    one = list(StepSampler(3, 6, 8))
    assert one == list(range(24, 48))  # one process: items 24-47 in order, batch s = items 8s-8s+7
    for n in (2, 4):
        shares = [list(StepSampler(3, 6, 8, rank, n)) for rank in range(n)]
        assert all(len(s) == len(StepSampler(3, 6, 8, 0, n)) == 3 * 8 // n for s in shares)
        for k in range(3):  # per step: the ranks' parts, in rank order, are the global batch
            per_step = [s[k * 8 // n:(k + 1) * 8 // n] for s in shares]
            assert sum(per_step, []) == one[k * 8:(k + 1) * 8]
    with pytest.raises(ConfigError) as exc:
        local_batch_size(6, 4)
    assert str(exc.value) == (
        "train.batch_size 6 cannot be split over 4 processes; give a multiple of 4 (--set train.batch_size=4 or 8) "
        "or another number of processes"
    )


def test_nproc_launches_the_same_command_in_each_process(tiny, tmp_path, monkeypatch):
    store, config = tiny
    launched = []
    monkeypatch.setattr("hapose.pipelines.train.distributed.launch_local",
                        lambda n, argv: launched.append((n, argv)) or 0)
    r = runner.invoke(app, ["train", str(store), str(tmp_path / "run"), "--config", str(config), "--set",
                            "train.lr=2e-3", "--set", "train.seed=3", "--steps", "6", "--resume", "--quiet",
                            "--nproc", "2"], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    assert r.stdout == ""  # rank 0 reports the run
    assert launched == [(2, ["train", str(store), str(tmp_path / "run"), "--preset", "cpu", "--config", str(config),
                             "--set", "train.lr=2e-3", "--set", "train.seed=3", "--steps", "6", "--resume",
                             "--quiet"])]


def test_nproc_refuses_a_batch_it_cannot_split_and_a_process_of_torchrun(tiny, tmp_path, monkeypatch):
    store, config = tiny
    r = runner.invoke(app, ["train", str(store), str(tmp_path / "run"), "--config", str(config), "--nproc", "3"])
    assert r.exit_code == 2
    assert r.stderr == (
        "error: train.batch_size 4 cannot be split over 3 processes; give a multiple of 3 (--set "
        "train.batch_size=3 or 6) or another number of processes\n"
    )
    monkeypatch.setenv("RANK", "0")
    monkeypatch.setenv("WORLD_SIZE", "2")
    r = runner.invoke(app, ["train", str(store), str(tmp_path / "run"), "--config", str(config), "--nproc", "2"])
    assert r.exit_code == 2
    assert r.stderr == "error: --nproc 2 in a process that torchrun started; give torchrun --nproc_per_node\n"
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_two_processes_match_one_and_a_run_of_two_resumes_with_one(tiny, tmp_path):
    pytest.importorskip("tensorboard")  # installed with the test extras (scripts/setup.sh)
    store, config = tiny
    one, two = tmp_path / "one", tmp_path / "two"
    r = run(two_processes(store, two, config))
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("trained 4 steps in ") and r.stdout.count("trained") == 1  # rank 0 alone
    assert r.stderr == ""
    in_process(one_process(store, one, config))

    # Rank 0 alone wrote the run folder: one event per step and validation, the config, checkpoints.
    a, b = events(one), events(two)
    assert [(e["event"], e["step"]) for e in b] == [(e["event"], e["step"]) for e in a] == [
        ("train", 1), ("train", 2), ("val", 2), ("train", 3), ("train", 4), ("val", 4)]
    for x, y in zip(a, b):  # the same windows: the loss of the whole batch and the validation alike
        for key in ("loss", "loss_translation", "loss_rotation", "ape_t", "ape_r"):
            if key in x:
                assert y[key] == pytest.approx(x[key], rel=1e-5), (x["step"], key)
    assert yaml.safe_load((two / "config.yaml").read_text()) == yaml.safe_load((one / "config.yaml").read_text())
    assert sorted(p.name for p in (two / "checkpoints").iterdir()) == ["last.pt", "step_0000002.pt", "step_0000004.pt"]
    assert len(list((two / "tensorboard").glob("events.out.tfevents.*"))) == 1

    # The checkpoints are a single process's (no DDP "module." prefix) and carry each rank's RNG.
    last_one = read_checkpoint(one / "checkpoints" / "last.pt").state
    last_two_checkpoint = read_checkpoint(two / "checkpoints" / "last.pt")
    last_two = last_two_checkpoint.state
    assert len(last_two["rng"]["ranks"]) == 2 and "ranks" not in last_one["rng"]
    assert_weights_close(last_one["model"], last_two["model"])
    last_two_checkpoint.load_model()
    half = read_checkpoint(one / "checkpoints" / "step_0000002.pt").state["model"]
    moved = max(float((half[k] - last_one["model"][k]).abs().max()) for k in half)
    assert moved > 20 * ATOL  # steps 3-4 move the weights far more than the tolerance

    # The run of 2 cut after step 2, resumed with 1 process: steps 3 and 4 as the uninterrupted runs.
    cut = tmp_path / "two-cut"
    (cut / "checkpoints").mkdir(parents=True)
    shutil.copy(two / "checkpoints" / "step_0000002.pt", cut / "checkpoints" / "last.pt")
    assert in_process(one_process(store, cut, config, "--resume")).stdout.startswith("trained 4 steps in ")
    resumed = read_checkpoint(cut / "checkpoints" / "last.pt").state
    assert_weights_close(resumed["model"], last_two["model"])
    assert_weights_close(resumed["model"], last_one["model"])
    assert [e["step"] for e in events(cut) if e["event"] == "train"] == [3, 4]


@pytest.mark.slow
def test_a_run_of_one_resumes_with_two_under_torchrun(tiny, tmp_path):
    store, config = tiny
    one, cut = tmp_path / "one", tmp_path / "one-cut"
    in_process(one_process(store, one, config))
    (cut / "checkpoints").mkdir(parents=True)
    shutil.copy(one / "checkpoints" / "step_0000002.pt", cut / "checkpoints" / "last.pt")
    r = run(under_torchrun(store, cut, config))
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("trained 4 steps in ")
    assert_weights_close(read_checkpoint(cut / "checkpoints" / "last.pt").state["model"],
                         read_checkpoint(one / "checkpoints" / "last.pt").state["model"])
    assert [(e["event"], e["step"]) for e in events(cut)] == [("train", 3), ("train", 4), ("val", 4)]


@pytest.mark.slow
def test_an_error_in_one_rank_ends_the_run_with_its_one_line(tiny, tmp_path):
    """Sequence 00 lost its scans, and only rank 1 draws from it at step 1: rank 1 names the
    missing scan and exits, rank 0 (waiting for rank 1's gradients) is ended, no hang."""
    store, config = tiny
    bad = tmp_path / "bad.zarr"
    shutil.copytree(store, bad)
    for chunk in (bad / "00" / "points" / "c").glob("*/0/0"):
        chunk.unlink()
    cfg = load_run_config("cpu", config)

    def step_one(seed):  # the sequences of step 1's windows, 2 a rank
        ds = WindowDataset(str(bad), ["00", "01"], cfg.model, augment=cfg.train.augment, length=4, seed=seed)
        return [ds.spec(i, np.random.default_rng([seed, i])).sequence for i in range(4)]

    seed = next(s for s in range(50) if step_one(s)[:2] == ["01", "01"] and "00" in step_one(s)[2:])
    ds = WindowDataset(str(bad), ["00", "01"], cfg.model, augment=cfg.train.augment, length=4, seed=seed)
    with pytest.raises(DamagedScanError) as exc:
        ds[step_one(seed).index("00", 2)]  # what rank 1 meets
    out = tmp_path / "run"
    r = run(["hapose", "train", bad, out, "--config", config, "--set", f"train.seed={seed}", "--nproc", "2",
             "--quiet"], timeout=120)
    assert r.returncode == 2
    assert r.stderr == f"error: {exc.value}\n"
    assert r.stdout == "" and events(out) == []


def test_scale_out_doc_gives_the_commands_these_tests_run():
    text = (REPO / "docs" / "scale-out.md").read_text()
    start = text.index("\n## Training with torchrun\n")
    end = text.find("\n## ", start + 1)
    (block,) = re.findall(r"```bash\n(.*?)```", text[start:end if end > 0 else None], flags=re.S)
    assert block.splitlines() == [
        " ".join(two_processes("store.zarr", "runs/two", "tiny.yaml")),
        " ".join(one_process("store.zarr", "runs/one", "tiny.yaml")),
        " ".join(one_process("store.zarr", "runs/two-cut", "tiny.yaml", "--resume")),
        " ".join(under_torchrun("store.zarr", "runs/one-cut", "tiny.yaml")),
    ]
