"""Shared fixtures: the real KITTI sample (skipped when absent), tiny synthetic KITTI trees, a
dask cluster, an S3-compatible server and static HTTP servers reused by the tests that need one."""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import re
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from drives import write_kitti_tree
from sharing import S3_KEY, S3_REGION, S3_SECRET, http_server_args, s3_options

REPO = Path(__file__).resolve().parents[1]


def _shared(env: str, default: str) -> Path:
    return Path(os.environ.get(env, REPO / default)).resolve()


KITTI_SAMPLE = _shared("HAPOSE_KITTI_SAMPLE", "../shared/kitti")
KITTI_BAD = _shared("HAPOSE_KITTI_BAD", "../shared/kitti_bad")


@pytest.fixture(scope="session")
def kitti_sample() -> Path:
    """The real KITTI sample (seq 00 frames 0-10; 03, 05, 07 frames 0-9)."""
    if not (KITTI_SAMPLE / "sequences").is_dir():
        pytest.skip(f"real KITTI sample not found at {KITTI_SAMPLE} (set HAPOSE_KITTI_SAMPLE)")
    return KITTI_SAMPLE


@pytest.fixture(scope="session")
def kitti_bad() -> Path:
    """Real broken KITTI inputs (corrupt_scan/, calib_without_tr/)."""
    if not (KITTI_BAD / "corrupt_scan").is_dir():
        pytest.skip(f"broken KITTI inputs not found at {KITTI_BAD} (set HAPOSE_KITTI_BAD)")
    return KITTI_BAD


@pytest.fixture
def tiny_kitti(tmp_path: Path) -> Path:
    return write_kitti_tree(tmp_path / "kitti")


@pytest.fixture
def kitti_tree(tmp_path: Path):
    """A factory of tiny KITTI trees under tmp_path: ``kitti_tree("name", num_scans=6)`` -> root
    (the arguments of :func:`write_kitti_tree`)."""
    return lambda name="kitti", **kwargs: write_kitti_tree(tmp_path / name, **kwargs)


@pytest.fixture(scope="session")
def dask_client():
    """A two-worker local dask cluster shared by the tests that run the parallel pipeline."""
    from hapose.pipelines.cluster import dask_client as make_client

    with make_client(workers=2) as client:
        yield client


@pytest.fixture(scope="session")
def dask_cluster(tmp_path_factory):
    """A real dask cluster on loopback: ``dask scheduler`` and two single-threaded ``dask worker``
    processes (``worker-0``, ``worker-1``), every one stopped at the end; a
    :class:`cluster.DaskCluster`. Shared: a test that kills a worker starts a cluster of its own
    (:func:`cluster.start_cluster`)."""
    from cluster import start_cluster

    with start_cluster(tmp_path_factory.mktemp("dask-cluster"), n_workers=2) as cluster:
        yield cluster


@pytest.fixture(scope="session")
def sample_store(kitti_sample, dask_client, tmp_path_factory) -> Path:
    """The real KITTI sample (4 sequences, 41 scans) preprocessed with the fast preset."""
    from hapose.pipelines.preprocess import run_preprocess
    from hapose.preprocess import load_preprocess_config

    loc = tmp_path_factory.mktemp("sample-store") / "store.zarr"
    run_preprocess(kitti_sample, loc, config=load_preprocess_config("fast"), client=dask_client, progress=False)
    return loc


@pytest.fixture
def umask_027():
    """The test runs under umask 027 (files 0640, not the 0644 of the usual 022), then the old
    umask is back."""
    old = os.umask(0o027)
    try:
        yield 0o640
    finally:
        os.umask(old)


@dataclass
class S3Server:
    """An S3-compatible server (moto) on loopback, as :func:`s3_server` yields it.

    Attributes:
        endpoint_url: ``http://127.0.0.1:PORT``.
        storage_options: s3fs's keyword arguments for it (endpoint, region, fixed credentials), as
            ``fsspec.filesystem("s3", **storage_options)`` or hapose's ``storage_options=`` take them.
        cli_options: the same as ``--storage-option key=value`` arguments of the CLI.
        requests: ``(method, path, status)`` of every request the server has answered, in order.
    """

    endpoint_url: str
    storage_options: dict
    cli_options: list[str]
    requests: list[tuple[str, str, str]] = field(default_factory=list)
    _names: itertools.count = field(default_factory=itertools.count)

    def new_bucket(self, prefix: str = "bucket") -> str:
        """Create an empty bucket of a name no other test has used; its name."""
        import s3fs

        name = f"{prefix}-{next(self._names)}"
        s3fs.S3FileSystem(**self.storage_options, skip_instance_cache=True).mkdir(name)
        return name


class _RequestLog(logging.Handler):
    """Keeps the requests that werkzeug (moto's server) logs: ``"GET /path HTTP/1.1" 200 -``."""

    def __init__(self, requests: list):
        super().__init__(logging.INFO)
        self.requests = requests

    def emit(self, record: logging.LogRecord) -> None:
        if len(record.args or ()) == 3 and isinstance(record.args[0], str):
            # werkzeug colours the line of a status other than 200
            line = re.sub(r"\x1b\[[0-9;]*m", "", record.args[0])
            method, _, rest = line.partition(" ")
            self.requests.append((method, rest.rsplit(" ", 1)[0], str(record.args[1])))


@pytest.fixture(scope="session")
def s3_server():
    """A moto S3 server in a thread on 127.0.0.1 (a free port) for the session; an :class:`S3Server`.

    Each test makes its own bucket (``s3_server.new_bucket()``). Credentials are fixed test values,
    so nothing reads ``~/.aws`` or the instance metadata service."""
    pytest.importorskip("s3fs")
    moto_server = pytest.importorskip("moto.server")

    server = moto_server.ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    requests: list = []
    werkzeug_log = logging.getLogger("werkzeug")
    handler = _RequestLog(requests)
    old_level, old_propagate = werkzeug_log.level, werkzeug_log.propagate
    # INFO: werkzeug logs each request at INFO; not propagated, so no request line reaches the output
    werkzeug_log.setLevel(logging.INFO)
    werkzeug_log.propagate = False
    werkzeug_log.addHandler(handler)
    server.start()
    try:
        host, port = server.get_host_and_port()
        endpoint = f"http://{host}:{port}"
        options = {"endpoint_url": endpoint, "key": S3_KEY, "secret": S3_SECRET,
                   "client_kwargs": {"region_name": S3_REGION}}
        yield S3Server(endpoint, options, s3_options(endpoint), requests)
    finally:
        server.stop()
        werkzeug_log.removeHandler(handler)
        werkzeug_log.setLevel(old_level)
        werkzeug_log.propagate = old_propagate


@dataclass
class StaticHTTPServer:
    """``python -m http.server`` serving a folder on loopback, as :func:`http_server` starts it.

    Attributes:
        url: ``http://127.0.0.1:PORT`` (the folder's root).
        log: the server's request log (its stderr), one ``"GET /path HTTP/1.1" 200 -`` line a request.
        process: the server's process (``stop()`` ends it: a server gone mid-read).
    """

    url: str
    log: Path
    process: subprocess.Popen

    def stop(self) -> None:
        self.process.terminate()
        self.process.wait(timeout=10)

    def requests(self) -> list[tuple[str, str, str]]:
        """``(method, path, status)`` of every request answered so far, in order."""
        got = []
        for line in self.log.read_text().splitlines():
            m = re.search(r'"(\w+) (\S+) HTTP/[\d.]+" (\d+)', line)
            if m:
                got.append(m.groups())
        return got


@pytest.fixture
def http_server(tmp_path):
    """A factory: ``http_server(folder)`` serves ``folder`` with ``python -m http.server`` (a
    subprocess on 127.0.0.1, a free port) until the test ends; a :class:`StaticHTTPServer`.

    Python's server (3.11) answers a range request with the whole file, and it lists folders;
    hapose must use neither (see tests/store/test_remote_store.py)."""
    procs = []

    def serve(folder: Path) -> StaticHTTPServer:
        log = tmp_path / f"http-{len(procs)}.log"
        err = log.open("w")
        # port 0: the kernel picks a free one, and the server prints it (unbuffered: -u)
        proc = subprocess.Popen([sys.executable, "-u", *http_server_args(folder)], stdout=subprocess.PIPE, stderr=err,
                                text=True)
        procs.append((proc, err))
        line = proc.stdout.readline()
        m = re.search(r"port (\d+)", line)
        assert m, f"http.server did not start: {line!r}"
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:  # it prints before it accepts: wait for the socket
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", int(m.group(1))), timeout=1):
                break
            time.sleep(0.05)
        return StaticHTTPServer(f"http://127.0.0.1:{m.group(1)}", log, proc)

    yield serve
    for proc, err in procs:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(timeout=10)
        err.close()
