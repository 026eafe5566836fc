"""kiss-icp's dataset loaders (``kiss_icp.datasets.dataset_factory``), as the folder and rosbag
formats use them: made quietly (their prints go to the log, their ``sys.exit`` becomes an error
naming the drive), their x y z given a reflectance of 0."""

from __future__ import annotations

import contextlib
import io
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from hapose.errors import InvalidDatasetError

logger = logging.getLogger(__name__)

T = TypeVar("T")


def with_reflectance(xyz: np.ndarray) -> np.ndarray:
    """``(N, 3)`` x y z -> ``(N, 4)`` float32 x y z reflectance, the reflectance 0."""
    out = np.zeros((len(xyz), 4), dtype=np.float32)
    out[:, :3] = xyz
    return out


def kiss_dataset(loader: str, path: Path, **kwargs: Any) -> Any:
    """kiss-icp's dataset ``loader`` (``generic``, ``rosbag``) on the drive at ``path``."""
    from kiss_icp.datasets import dataset_factory

    return dataset_factory(loader, data_dir=Path(path), **kwargs)


def quiet(fn: Callable[[], T], path: Path) -> T:
    """Run a kiss-icp loader call with its prints sent to the log, and its ``sys.exit`` turned
    into an error naming ``path``.

    Raises:
        InvalidDatasetError: the loader gave up (what it printed, in one line).
    """
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            return fn()
    except SystemExit:
        said = " ".join(buf.getvalue().split())
        raise InvalidDatasetError(f"{path} cannot be read by kiss-icp's loader ({said or 'it gave up'})") from None
    finally:
        for line in buf.getvalue().splitlines():
            if line.strip():
                logger.debug("kiss-icp: %s", line.strip())
