"""``--storage-option`` on every command that opens a store: a bad one is one line and exit code 2,
before anything is read or written."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from hapose.cli.app import app

runner = CliRunner()

EXPECTED = ("error: --storage-option 'endpoint_url': expected KEY=VALUE (e.g. endpoint_url=http://127.0.0.1:9000, "
            "anon=true, client_kwargs.region_name=eu-west-1)\n")


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


@pytest.mark.parametrize("command", [
    ["preprocess", "{kitti}", "s3://bucket/kitti.zarr"],
    ["inspect", "s3://bucket/kitti.zarr"],
    ["train", "s3://bucket/kitti.zarr", "{tmp}/run"],
    ["predict", "s3://bucket/kitti.zarr", "{tmp}/out"],
])
def test_a_malformed_storage_option_is_one_line(command, tiny_kitti, tmp_path):
    args = [a.format(kitti=tiny_kitti, tmp=tmp_path) for a in command]
    r = invoke(*args, "--storage-option", "anon=true", "--storage-option", "endpoint_url")
    assert r.exit_code == 2
    assert r.stderr == EXPECTED
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kitti"]  # no run folder, no output


def test_an_option_the_filesystem_does_not_take_is_one_line(tmp_path):
    pytest.importorskip("s3fs")
    r = invoke("inspect", "s3://bucket/kitti.zarr", "--storage-option", "endpoit_url=http://127.0.0.1:9000")
    assert r.exit_code == 2
    assert r.stderr.startswith("error: --storage-option endpoit_url: s3:// stores (s3fs.S3FileSystem) take no option "
                               "'endpoit_url'; did you mean endpoint_url? it takes: anon, ")
    assert r.stderr.count("\n") == 1
    r = invoke("inspect", tmp_path / "store.zarr", "--storage-option", "anon=true")
    assert r.exit_code == 2
    assert r.stderr == (f"error: {tmp_path / 'store.zarr'} is a local store; --storage-option applies only to URL "
                        "stores (s3://, http(s)://)\n")


def test_preprocess_into_http_is_refused(tiny_kitti):
    r = invoke("preprocess", tiny_kitti, "http://127.0.0.1:9/kitti.zarr", "--quiet")
    assert r.exit_code == 2
    assert r.stderr == ("error: http://127.0.0.1:9/kitti.zarr: an http:// store can only be read; preprocess into a "
                        "folder or an s3:// URL, then serve that\n")
