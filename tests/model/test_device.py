"""Which torch device a run uses (hapose.model.device)."""

from __future__ import annotations

import pytest
import torch

from hapose.errors import ConfigError
from hapose.model.device import resolve_device


def test_auto_is_cuda_when_torch_sees_one():
    assert resolve_device("auto") == ("cuda" if torch.cuda.is_available() else "cpu")
    assert resolve_device("cpu") == "cpu"


def test_an_unknown_device_is_one_line():
    with pytest.raises(ConfigError, match=r"^--device 'gpu': expected cpu, cuda or auto$"):
        resolve_device("gpu")


def test_cuda_without_a_cuda_device_is_refused(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ConfigError, match="no CUDA device; use --device cpu"):
        resolve_device("cuda")
    assert resolve_device("auto") == "cpu"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert resolve_device("cuda") == "cuda" and resolve_device("auto") == "cuda"
