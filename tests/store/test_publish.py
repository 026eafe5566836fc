"""``hapose publish``: the complete sequences of a store copied to a folder, a zip file or S3, byte
for byte, verified, and read back by every command that reads a store."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hapose.cli.app import app
from hapose.errors import OutputError, StoreError
from hapose.store import PoseStore
from hapose.store.publish import publish_store


def invoke(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def two_sequence_store(kitti_sample, dask_client, tmp_path_factory) -> Path:
    """Sequences 05 and 07 of the real sample (fast preset), 07 then marked incomplete, as an
    interrupted run leaves it."""
    import zarr

    from hapose.pipelines.preprocess import run_preprocess
    from hapose.preprocess import load_preprocess_config

    loc = tmp_path_factory.mktemp("pub") / "store.zarr"
    run_preprocess(kitti_sample, loc, config=load_preprocess_config("fast"), sequences="05,07", client=dask_client,
                   progress=False)
    root = zarr.open_group(loc, mode="r+")
    seqs = dict(root.attrs["sequences"])
    seqs["07"] = {**seqs["07"], "complete": False}
    root.attrs["sequences"] = seqs
    return loc


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_publish_to_a_folder_copies_the_complete_sequences_byte_for_byte(two_sequence_store, tmp_path):
    out = tmp_path / "shared.zarr"
    report = publish_store(two_sequence_store, out)
    assert (report.sequences, report.skipped, report.scans_verified) == (["05"], ["07"], 10)
    src, dst = _files(two_sequence_store), _files(out)
    assert sorted(dst) == sorted(k for k in src if k == "zarr.json" or k.startswith("05/"))
    assert all(dst[k] == src[k] for k in dst if k != "zarr.json")
    root = json.loads(dst["zarr.json"])
    assert sorted(root["attributes"]["sequences"]) == ["05"]
    assert PoseStore(out).verify() == {"05": 10}
    assert PoseStore(out).fingerprint == PoseStore(two_sequence_store).fingerprint
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary copy left


def test_publish_to_a_zip_file_is_read_by_inspect_and_predict(two_sequence_store, tmp_path):
    out = tmp_path / "shared.zip"
    r = invoke("publish", two_sequence_store, out, "-q")
    assert r.exit_code == 0, r.output
    assert r.stdout.splitlines()[-1].startswith(f"published sequence 05 (10 scans verified) to {out}")
    with zipfile.ZipFile(out) as zf:
        names = zf.namelist()
    assert "zarr.json" in names and all(n == "zarr.json" or n.startswith("05/") for n in names)
    for location in (out, f"zip://{out}"):
        r = invoke("inspect", location, "--verify", "-q")
        assert r.exit_code == 0, r.output
        assert "verified: 10 scans of 1 sequences match their checksums and fingerprints" in r.stdout
    r = invoke("predict", out, tmp_path / "pred", "-q", "--device", "cpu")
    assert r.exit_code == 0, r.output
    r2 = invoke("predict", two_sequence_store, tmp_path / "pred-src", "-q", "--device", "cpu", "--sequences", "05")
    assert r2.exit_code == 0, r2.output
    assert (tmp_path / "pred" / "05.txt").read_bytes() == (tmp_path / "pred-src" / "05.txt").read_bytes()


@pytest.mark.slow
def test_publish_to_s3_and_read_it_back(two_sequence_store, s3_server, tmp_path):
    bucket = s3_server.new_bucket()
    url = f"s3://{bucket}/team/kitti.zarr"
    r = invoke("publish", two_sequence_store, url, "-q", *s3_server.cli_options)
    assert r.exit_code == 0, r.output
    copy = PoseStore(url, storage_options=s3_server.storage_options)
    assert copy.complete_sequences == ["05"] and copy.fingerprint == PoseStore(two_sequence_store).fingerprint
    src = PoseStore(two_sequence_store).sequence("05")
    np.testing.assert_array_equal(copy.sequence("05").scan(3), src.scan(3))
    # and S3 -> a local zip
    r = invoke("publish", url, tmp_path / "from-s3.zip", "-q", *s3_server.cli_options)
    assert r.exit_code == 0, r.output
    assert PoseStore(tmp_path / "from-s3.zip").verify() == {"05": 10}
    # a second publish into the same prefix is refused
    r = invoke("publish", two_sequence_store, url, "-q", *s3_server.cli_options)
    assert r.exit_code == 2 and r.stderr.startswith(f"error: {url} already holds ")


def test_publish_refuses_a_destination_that_exists(two_sequence_store, tmp_path):
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "a.txt").write_text("mine\n")
    r = invoke("publish", two_sequence_store, tmp_path / "notes")
    assert (r.exit_code, r.stderr) == (
        2, f"error: {tmp_path / 'notes'} is not empty; publish writes a new store: choose a new or empty folder\n")
    assert (tmp_path / "notes" / "a.txt").read_text() == "mine\n"
    (tmp_path / "x.zip").write_bytes(b"PK")
    with pytest.raises(OutputError) as e:
        publish_store(two_sequence_store, tmp_path / "x.zip")
    assert str(e.value) == f"{tmp_path / 'x.zip'} exists; publish writes a new zip file: choose another name"
    assert (tmp_path / "x.zip").read_bytes() == b"PK"


def test_a_store_of_a_newer_schema_is_one_line_naming_both_versions(two_sequence_store, tmp_path):
    import shutil

    import hapose
    from hapose.store.schema import SCHEMA_VERSION

    newer = tmp_path / "newer.zarr"
    shutil.copytree(two_sequence_store, newer)
    meta = json.loads((newer / "zarr.json").read_text())
    meta["attributes"]["hapose"].update(schema_version=SCHEMA_VERSION + 1, hapose_version="9.0.0")
    (newer / "zarr.json").write_text(json.dumps(meta))
    with pytest.raises(StoreError) as e:
        PoseStore(newer)
    assert SCHEMA_VERSION == 3
    assert str(e.value) == (
        f"{newer} was written by hapose 9.0.0 with store schema 4; this hapose {hapose.__version__} reads schemas "
        "1, 2 and 3: upgrade hapose to read it"
    )
    r = invoke("publish", newer, tmp_path / "out.zip")
    assert (r.exit_code, r.stderr) == (2, f"error: {e.value}\n")
    assert not (tmp_path / "out.zip").exists()
