"""Stores on S3 (a moto server on loopback, s3fs) and HTTP (``python -m http.server``): storage
options, consolidated metadata, what opening and reading cost in requests, forked readers."""

from __future__ import annotations

import json
import multiprocessing
import queue

import fsspec
import numpy as np
import pytest

from hapose.errors import ConfigError, IntegrityError, StoreError, StoreNotFoundError
from hapose.preprocess import PreprocessConfig, ScanResult
from hapose.store import PoseStore, SequenceMeta, StoreWriter, write_shard
from hapose.store.location import check_storage_options, parse_storage_options
from hapose.store.schema import shard_bounds

F, P, S = 7, 16, 3  # 3 shards: scans 0-2, 3-5, 6


def config() -> PreprocessConfig:
    return PreprocessConfig.model_validate({"padding": {"max_points": P}, "store": {"scans_per_shard": S}})


def meta(name="00") -> SequenceMeta:
    poses = np.tile(np.eye(4), (F, 1, 1))
    poses[:, 0, 3] = np.arange(F) * 0.8
    return SequenceMeta(name=name, frame_ids=np.arange(F, dtype=np.int64), timestamps=np.arange(F) * 0.1,
                        T_cam0_velo=np.eye(4), poses_velo=poses, source_fingerprint="sha256:src")


def write(location, options=None, name="00", seed=0) -> list[np.ndarray]:
    """A sequence of F random scans into a store (as preprocess does); the scans' valid rows."""
    rng = np.random.default_rng(seed)
    rows = []
    with StoreWriter(location, config(), storage_options=options) as w:
        for k in w.plan_sequence(meta(name)):
            results = []
            for _ in range(*shard_bounds(k, F, S)):
                n = int(rng.integers(4, P + 1))
                pts = np.zeros((P, 7), np.float32)
                pts[:n] = rng.normal(size=(n, 7))
                results.append(ScanResult(points=pts, num_points=n, ground_plane=np.array([0, 0, 1, 1.7])))
                rows.append(pts[:n])
            write_shard(str(location), name, k, S, F, results, storage_options=options)
        w.finish_sequence(name)
    return rows


# --- storage options ----------------------------------------------------------------------------


def test_storage_options_are_parsed_into_typed_nested_values():
    assert parse_storage_options([
        "endpoint_url=http://127.0.0.1:9000", "anon=true", "use_ssl=False", "max_concurrency=4",
        "listings_expiry_time=0.5", "client_kwargs.region_name=eu-west-1", "config_kwargs.retries.max_attempts=2",
        "version_aware=none", "key=0123", "secret=true", 'requester_pays="1"', "headers.X-Id=7",
    ]) == {
        "endpoint_url": "http://127.0.0.1:9000", "anon": True, "use_ssl": False, "max_concurrency": 4,
        "listings_expiry_time": 0.5, "client_kwargs": {"region_name": "eu-west-1"},
        "config_kwargs": {"retries": {"max_attempts": 2}}, "version_aware": None,
        # credentials and headers stay strings; quotes keep a value a string
        "key": "0123", "secret": "true", "requester_pays": "1", "headers": {"X-Id": "7"},
    }


@pytest.mark.parametrize("items, line", [
    (["endpoint_url"], "--storage-option 'endpoint_url': expected KEY=VALUE (e.g. endpoint_url=http://127.0.0.1:9000, "
     "anon=true, client_kwargs.region_name=eu-west-1)"),
    (["=1"], "--storage-option '=1': expected KEY=VALUE (e.g. endpoint_url=http://127.0.0.1:9000, anon=true, "
     "client_kwargs.region_name=eu-west-1)"),
    (["anon=true", "anon=false"], "--storage-option 'anon=false': anon is given twice; give it once"),
    (["client_kwargs=1", "client_kwargs.region_name=x"],
     "--storage-option 'client_kwargs.region_name=x': client_kwargs already has a value"),
])
def test_bad_storage_options_are_one_line(items, line):
    with pytest.raises(ConfigError) as exc:
        parse_storage_options(items)
    assert str(exc.value) == line


def test_options_the_filesystem_does_not_take_are_refused(tmp_path):
    pytest.importorskip("s3fs")
    check_storage_options("s3://b/x", {"endpoint_url": "http://h", "client_kwargs": {"anything": 1}, "anon": True,
                                       "skip_instance_cache": True})
    with pytest.raises(ConfigError) as exc:
        check_storage_options("s3://b/x", {"endpoit_url": "http://h"})
    assert str(exc.value).startswith("--storage-option endpoit_url: s3:// stores (s3fs.S3FileSystem) take no option "
                                     "'endpoit_url'; did you mean endpoint_url? it takes: anon, ")
    # aiohttp's request options are the HTTP filesystem's
    check_storage_options("https://h/x", {"headers": {"Authorization": "Bearer t"}, "block_size": 0})
    with pytest.raises(ConfigError) as exc:
        check_storage_options("https://h/x", {"anon": True})
    assert str(exc.value).startswith("--storage-option anon: https:// stores (fsspec.HTTPFileSystem) take no option "
                                     "'anon'; ")
    with pytest.raises(ConfigError) as exc:
        PoseStore(tmp_path / "s.zarr", storage_options={"anon": True})
    assert str(exc.value) == (
        f"{tmp_path / 's.zarr'} is a local store; --storage-option applies only to URL stores (s3://, http(s)://)"
    )


# --- consolidated metadata (local: no server needed) ---------------------------------------------


def root_json(location) -> dict:
    return json.loads((location / "zarr.json").read_bytes())


def test_a_finished_sequence_leaves_the_metadata_consolidated_and_a_new_one_drops_it(tmp_path):
    loc = tmp_path / "s.zarr"
    write(loc)
    nodes = root_json(loc)["consolidated_metadata"]["metadata"]
    assert {"00", "00/points", "00/checksums", "00/poses"} <= set(nodes)
    assert nodes["00/points"]["shape"] == [F, P, 7]
    w = StoreWriter(loc, config())
    w.plan_sequence(meta("01"))  # a structural change: no stale description of the store is left
    assert "consolidated_metadata" not in root_json(loc) or root_json(loc)["consolidated_metadata"] is None
    w.close()
    write(loc, name="01", seed=1)
    assert {"00/points", "01/points"} <= set(root_json(loc)["consolidated_metadata"]["metadata"])


def test_a_store_without_consolidated_metadata_gets_it_when_a_run_ends(tmp_path):
    loc = tmp_path / "s.zarr"
    write(loc)
    old = root_json(loc)
    del old["consolidated_metadata"]  # as an earlier hapose wrote it
    (loc / "zarr.json").write_text(json.dumps(old))
    with StoreWriter(loc, config()):
        pass  # nothing to write: a re-run over a complete store
    assert "00/points" in root_json(loc)["consolidated_metadata"]["metadata"]
    before = (loc / "zarr.json").read_bytes()
    with StoreWriter(loc, config()):
        pass
    assert (loc / "zarr.json").read_bytes() == before  # written once, not on every run


# --- S3 -------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def s3_store(s3_server):
    """A store of one sequence (F scans in 3 shards) written into a new bucket; (url, rows). The
    tests only read it."""
    url = f"s3://{s3_server.new_bucket()}/s.zarr"
    return url, write(url, s3_server.storage_options)


def test_s3_store_round_trip_and_summary(s3_server, s3_store):
    url, rows = s3_store
    ps = PoseStore(url, storage_options=s3_server.storage_options)
    seq = ps.sequence("00")
    for i, want in enumerate(rows):
        np.testing.assert_array_equal(seq.scan(i), want)
    assert ps.verify() == {"00": F}
    fs = fsspec.filesystem("s3", **s3_server.storage_options, skip_instance_cache=True)
    objects = fs.find(url, detail=True)
    # the summary's sizes come from one listing, on zarr's event loop (asyncio.run of zarr's
    # coroutine was the "attached to a different loop" of 'hapose inspect s3://...')
    assert ps.summary()["bytes_on_disk"] == sum(o["size"] for o in objects.values()) > 0
    assert ".hapose-lock" not in {k.rsplit("/", 1)[-1] for k in objects}


def test_opening_an_s3_store_and_reading_a_scan_takes_few_requests(s3_server, s3_store):
    url, rows = s3_store
    start = len(s3_server.requests)
    ps = PoseStore(url, storage_options=s3_server.storage_options)
    seq = ps.sequence("00")
    opened = s3_server.requests[start:]
    # one GET of the root zarr.json, whose consolidated metadata describes every group and array
    assert opened == [("GET", url.replace("s3://", "/") + "/zarr.json", "200")], opened
    np.testing.assert_array_equal(seq.scan(4), rows[4])
    read = s3_server.requests[start + 1:]
    # the shard's index and the scan's chunk (2), num_points and digests (one chunk a shard: 2 x 3;
    # the checksums, which reads do not check, are not read), the five metadata arrays of the
    # content fingerprint (5): 13, all GETs
    assert len(read) <= 13 and {m for m, _, _ in read} == {"GET"}, read
    seq.scan(5)  # the same shard: its index again and the chunk
    assert len(s3_server.requests) - start - 1 - len(read) <= 2


def _read_in_child(seq, out):
    try:
        out.put(seq.scan(5))
    except Exception as exc:  # noqa: BLE001 - what the child saw, to the parent
        out.put(f"{type(exc).__name__}: {exc}")


def test_a_sequence_opened_before_a_fork_reads_in_the_child(s3_server, s3_store):
    """DataLoader workers are forked from a process whose store connections belong to its own
    event loop; the child opens its own filesystem."""
    url, rows = s3_store
    seq = PoseStore(url, storage_options=s3_server.storage_options).sequence("00")
    np.testing.assert_array_equal(seq.scan(0), rows[0])  # the parent's connections now exist
    ctx = multiprocessing.get_context("fork")
    out = ctx.Queue()
    child = ctx.Process(target=_read_in_child, args=(seq, out))
    child.start()
    try:
        got = out.get(timeout=60)
    except queue.Empty:
        got = "the child hung"
    child.join(timeout=10)
    if child.is_alive():
        child.kill()
    assert not isinstance(got, str), got
    np.testing.assert_array_equal(got, rows[5])
    np.testing.assert_array_equal(seq.scan(6), rows[6])  # and the parent's still work


def test_s3_errors_are_one_line(s3_server, tmp_path):
    options = s3_server.storage_options
    with pytest.raises(StoreNotFoundError) as exc:
        PoseStore("s3://no-such-bucket/s.zarr", storage_options=options)
    assert str(exc.value) == ("s3://no-such-bucket/s.zarr does not exist (no s3://no-such-bucket/s.zarr/zarr.json); "
                              "create a store with 'hapose preprocess'")
    with pytest.raises(StoreError) as exc:
        StoreWriter("s3://no-such-bucket/s.zarr", config(), storage_options=options)
    assert str(exc.value) == ("s3://no-such-bucket/s.zarr: bucket no-such-bucket does not exist; create it first (or "
                              "check --storage-option endpoint_url and the credentials)")


# --- HTTP ---------------------------------------------------------------------------------------


def test_http_store_is_read_from_consolidated_metadata_without_listing(tmp_path, http_server):
    rows = write(tmp_path / "s.zarr")
    server = http_server(tmp_path)
    url = f"{server.url}/s.zarr"
    ps = PoseStore(url)
    seq = ps.sequence("00")
    assert server.requests() == [("GET", "/s.zarr/zarr.json", "200")]
    np.testing.assert_array_equal(seq.scan(4), rows[4])
    # Python's server sends a whole shard for a range: one download serves the index and the chunk
    assert len(server.requests()) <= 1 + 12
    for i, want in enumerate(rows):
        np.testing.assert_array_equal(seq.scan(i), want)
    assert ps.verify() == {"00": F}
    info = ps.summary()
    assert info["bytes_on_disk"] is None and info["sequences"][0]["bytes_stored"] is None
    assert info["bytes_uncompressed"] > 0
    # no folder was asked for (HTTP cannot list), and nothing was missing
    assert not [r for r in server.requests() if r[1].endswith("/") or r[2] != "200"], server.requests()


def test_http_stores_are_read_only_and_errors_are_one_line(tmp_path, http_server):
    server = http_server(tmp_path)
    with pytest.raises(StoreError) as exc:
        StoreWriter(f"{server.url}/s.zarr", config())
    assert str(exc.value) == (f"{server.url}/s.zarr: an http:// store can only be read; preprocess into a folder or "
                              "an s3:// URL, then serve that")
    with pytest.raises(StoreNotFoundError) as exc:
        PoseStore(f"{server.url}/none.zarr")
    assert str(exc.value) == (f"{server.url}/none.zarr does not exist (no {server.url}/none.zarr/zarr.json); create "
                              "a store with 'hapose preprocess'")
    with pytest.raises(StoreError) as exc:
        PoseStore("http://127.0.0.1:9/s.zarr")  # the discard port: nothing answers
    assert str(exc.value).startswith("http://127.0.0.1:9/s.zarr cannot be opened (ClientConnectorError: ")
    assert str(exc.value).endswith("; check the URL and that its server is up (docs/scale-out.md)")


def test_a_scan_that_does_not_arrive_is_not_called_damaged(tmp_path, http_server):
    write(tmp_path / "s.zarr")
    server = http_server(tmp_path)
    seq = PoseStore(f"{server.url}/s.zarr").sequence("00")
    server.stop()
    with pytest.raises(StoreError) as exc:
        seq.scan(0)
    assert not isinstance(exc.value, IntegrityError)  # which would say: rebuild the sequence
    assert str(exc.value).startswith(f"{server.url}/s.zarr: scan 0 of sequence 00 cannot be read (")
    assert str(exc.value).endswith("; check the URL and that its server is up (docs/scale-out.md)")
