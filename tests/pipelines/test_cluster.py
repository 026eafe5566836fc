"""The dask cluster both parallel pipelines run on (:mod:`hapose.pipelines.cluster`)."""

from __future__ import annotations

import logging

import pytest

import hapose.pipelines.cluster as cluster
from hapose.errors import ConfigError


def test_workers_are_all_cores_by_default_and_capped_there_with_one_warning(monkeypatch, caplog):
    monkeypatch.setattr(cluster, "default_workers", lambda: 3)
    with caplog.at_level(logging.WARNING, logger="hapose.pipelines.cluster"):
        assert (cluster.resolve_workers(None), cluster.resolve_workers(2)) == (3, 2)
        assert caplog.messages == []
        assert cluster.resolve_workers(8) == 3
    assert caplog.messages == ["--workers 8 exceeds the 3 cores this process may use; capped at 3"]


def test_default_workers_is_at_least_one():
    assert cluster.default_workers() >= 1


def test_a_malformed_scheduler_address_is_one_line():
    with pytest.raises(ConfigError) as exc:
        cluster.check_scheduler("localhost")
    assert str(exc.value) == (
        "--scheduler localhost: missing port number in address 'localhost'; give the scheduler's address, "
        "tcp://HOST:PORT"
    )
