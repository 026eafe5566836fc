"""The real KITTI sample (07, 10 scans, the fast preset) in a store on S3 (a moto server on
loopback, s3fs) and served over HTTP (``python -m http.server``): preprocess, resume after
SIGKILL, ``inspect --verify``, train and predict, through the commands docs/scale-out.md shows."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import fsspec
import pytest
from drives import tiny_run_yaml
from sharing import inspect_args, predict_args, preprocess_args, train_args
from typer.testing import CliRunner

from hapose.cli.app import app
from hapose.store import PoseStore

pytestmark = [pytest.mark.kitti, pytest.mark.slow]
runner = CliRunner()

#: a tiny network, one DataLoader worker: the worker is forked and opens the store itself
TINY = tiny_run_yaml(batch_size=2, num_workers=1, log_every=1)


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def tree_bytes(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def preprocess(kitti_sample: Path, store, client, **options) -> str:
    """What :func:`sharing.preprocess_args` runs, on the session's dask cluster (a cluster of its
    own would cost its start-up each time); the sequence's status."""
    from hapose.pipelines.preprocess import run_preprocess
    from hapose.preprocess import load_preprocess_config

    report = run_preprocess(kitti_sample, store, config=load_preprocess_config("fast"), sequences="07", client=client,
                            progress=False, **options)
    assert report.sequences["07"]["num_scans"] == 10 and report.scans_written > 0
    return report.sequences["07"]["status"]


@pytest.fixture(scope="module")
def local_store(kitti_sample, dask_client, tmp_path_factory) -> Path:
    """07 preprocessed into a folder: the reference, and what HTTP serves."""
    loc = tmp_path_factory.mktemp("local") / "kitti.zarr"
    assert preprocess(kitti_sample, loc, dask_client) == "written"
    return loc


@pytest.fixture(scope="module")
def s3_store(kitti_sample, s3_server, dask_client) -> str:
    """07 preprocessed into ``s3://BUCKET/kitti.zarr``: a ``hapose preprocess`` killed (SIGKILL,
    its dask worker too) after its first shard, then resumed; the URL."""
    bucket = s3_server.new_bucket("kitti")
    url = f"s3://{bucket}/kitti.zarr"
    cmd = [sys.executable, "-m", "hapose.cli.app", *preprocess_args(kitti_sample, url), *s3_server.cli_options]
    proc = subprocess.Popen(cmd, env={**os.environ, "PYTHONUNBUFFERED": "1"}, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    fs = fsspec.filesystem("s3", **s3_server.storage_options, skip_instance_cache=True, use_listings_cache=False)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None and not fs.glob(f"{bucket}/kitti.zarr/07/shard_done/c/*"):
        time.sleep(0.05)
    assert proc.poll() is None, "preprocess ended before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    killed = PoseStore(url, storage_options=s3_server.storage_options)
    assert not killed.sequence("07", require_complete=False).complete
    assert fs.exists(f"{bucket}/kitti.zarr/.hapose-lock")  # the killed writer's, taken over below

    # the same command again resumes it (here on the session's cluster, whose workers get the options)
    assert preprocess(kitti_sample, url, dask_client, storage_options=s3_server.storage_options) == "resumed"
    return url


def test_the_resumed_s3_store_equals_the_local_store_byte_for_byte(s3_store, s3_server, local_store):
    fs = fsspec.filesystem("s3", **s3_server.storage_options, skip_instance_cache=True, use_listings_cache=False)
    root = s3_store.removeprefix("s3://")
    remote = {key[len(root) + 1:]: fs.cat_file(key) for key in fs.find(root)}
    local = tree_bytes(local_store)
    # every key, the root zarr.json (attributes, consolidated metadata) included: nothing records
    # where a store lives, so nothing legitimately differs
    assert sorted(remote) == sorted(local)
    assert "zarr.json" in remote and "07/points/c/0/0/0" in remote
    assert [k for k in local if remote[k] != local[k]] == []


def test_inspect_verify_an_s3_store(s3_store, s3_server):
    r = invoke(*inspect_args(s3_store), *s3_server.cli_options)
    assert r.exit_code == 0, r.output
    assert r.stdout.startswith(f"store     {s3_store} (schema 3, hapose ")
    assert "\n07            10        0 " in r.stdout
    assert r.stdout.endswith("verified: 10 scans of 1 sequences match their checksums and fingerprints\n")


def test_the_aws_environment_variables_configure_s3(s3_store, s3_server, monkeypatch):
    monkeypatch.setenv("AWS_ENDPOINT_URL", s3_server.endpoint_url)
    monkeypatch.setenv("AWS_ACCESS_KEY_ID", "testing")
    monkeypatch.setenv("AWS_SECRET_ACCESS_KEY", "testing")
    monkeypatch.setenv("AWS_DEFAULT_REGION", "eu-west-1")
    r = invoke("inspect", s3_store, "--json")
    assert r.exit_code == 0, r.output
    assert '"name": "07"' in r.stdout


def train_and_predict(url: str, options: list[str], local_store: Path, tmp_path: Path) -> str:
    """Train 5 steps of the tiny network on ``url`` and predict from it; the predicted 07.txt,
    checked equal to a prediction from the local store with the same checkpoint."""
    (tmp_path / "tiny.yaml").write_text(TINY)
    run = tmp_path / "run"
    r = invoke(*train_args(url, run, tmp_path / "tiny.yaml"), *options)
    assert r.exit_code == 0, r.output
    assert r.stdout.startswith("trained 5 steps in ")
    checkpoint = run / "checkpoints" / "last.pt"
    r = invoke(*predict_args(url, tmp_path / "pred", checkpoint), *options)
    assert r.exit_code == 0, r.output
    assert r.stdout.startswith("sequence 07: 10 scans in 3 windows, ")
    predicted = (tmp_path / "pred" / "07.txt").read_text()
    assert predicted.count("\n") == 10
    r = invoke(*predict_args(str(local_store), tmp_path / "pred-local", checkpoint))
    assert r.exit_code == 0, r.output
    assert (tmp_path / "pred-local" / "07.txt").read_text() == predicted  # the same scans read
    return predicted


def test_train_and_predict_from_an_s3_store(s3_store, s3_server, local_store, tmp_path):
    train_and_predict(s3_store, s3_server.cli_options, local_store, tmp_path)


def test_an_http_store_is_inspected_trained_on_and_predicted_from(local_store, http_server, tmp_path):
    server = http_server(local_store.parent)
    url = f"{server.url}/{local_store.name}"
    r = invoke(*inspect_args(url))
    assert r.exit_code == 0, r.output
    assert "\nsize      unknown (an HTTP store cannot be listed), " in r.stdout
    assert r.stdout.endswith("verified: 10 scans of 1 sequences match their checksums and fingerprints\n")
    train_and_predict(url, [], local_store, tmp_path)
    requests = server.requests()
    # from the consolidated metadata alone: no folder asked for (HTTP cannot list), nothing missing
    assert requests and not [r for r in requests if r[1].endswith("/") or r[2] != "200"], requests
