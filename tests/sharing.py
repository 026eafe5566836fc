"""The commands of docs/scale-out.md's "Sharing a store: S3 and HTTP", as the tests run them
(tests/cli/test_remote_store_cli.py runs them; tests/docs/test_scale_out_sharing_doc.py checks the
page against them). A plain module on the tests' ``pythonpath``."""

from __future__ import annotations

from pathlib import Path

#: the credentials the S3 test server (moto) takes, and the region its buckets are made in
S3_KEY, S3_SECRET, S3_REGION = "testing", "testing", "eu-west-1"


def s3_options(endpoint_url: str) -> list[str]:
    """``--storage-option``s for the S3 server at ``endpoint_url``."""
    items = [f"endpoint_url={endpoint_url}", f"key={S3_KEY}", f"secret={S3_SECRET}",
             f"client_kwargs.region_name={S3_REGION}"]
    return [arg for item in items for arg in ("--storage-option", item)]


def preprocess_args(drive: str | Path, store: str) -> list[str]:
    """``hapose preprocess``: 07 of the KITTI sample (10 scans, 3 shards), the fast preset, one worker."""
    return ["preprocess", str(drive), store, "--sequences", "07", "--config", "fast", "--workers", "1", "--quiet"]


def inspect_args(store: str) -> list[str]:
    return ["inspect", store, "--verify", "--quiet"]


def train_args(store: str, run_dir: str | Path, config: str | Path) -> list[str]:
    """5 steps of the tiny network of ``config`` (tests/drives.py ``tiny_run_yaml``)."""
    return ["train", store, str(run_dir), "--config", str(config), "--steps", "5", "--quiet"]


def predict_args(store: str, out_dir: str | Path, checkpoint: str | Path) -> list[str]:
    return ["predict", store, str(out_dir), "--checkpoint", str(checkpoint), "--quiet"]


def http_server_args(folder: str | Path) -> list[str]:
    """Python's static server on a free loopback port (it prints the port) serving ``folder``."""
    return ["-m", "http.server", "0", "--bind", "127.0.0.1", "--directory", str(folder)]
