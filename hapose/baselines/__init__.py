"""Classical baselines behind one interface (scans in, poses out): Open3D's multiway registration
as the seed paper ran it, and KISS-ICP.

``BASELINES`` lists them by the name ``hapose baseline`` takes; :func:`make_baseline` builds one
from validated options. Writing their trajectories is :mod:`hapose.pipelines.baselines`'s job.
"""

from __future__ import annotations

from pydantic import ValidationError

from hapose.baselines.base import (
    ArrayScans,
    Baseline,
    BaselineResult,
    ScanSource,
    SubsetScans,
)
from hapose.baselines.kissicp import KissICPBaseline, KissICPConfig
from hapose.baselines.multiway import MultiwayConfig, Open3DMultiway
from hapose.config import StrictModel
from hapose.errors import ConfigError

#: name -> (the baseline's class, its config model)
BASELINES: dict[str, tuple[type[Open3DMultiway] | type[KissICPBaseline], type[StrictModel]]] = {
    "open3d-multiway": (Open3DMultiway, MultiwayConfig),
    "kiss-icp": (KissICPBaseline, KissICPConfig),
}


def check_baseline_name(name: str) -> None:
    """Raise a ConfigError listing the baselines when ``name`` is not one of them."""
    if name not in BASELINES:
        raise ConfigError(f"unknown baseline {name!r}; baselines: {', '.join(BASELINES)}")


def baseline_config(name: str, **options):
    """The validated config of baseline ``name``; options left ``None`` keep their default.

    Raises:
        ConfigError: an unknown baseline or an invalid option (one line naming it).
    """
    from hapose.config import validation_error

    check_baseline_name(name)
    model = BASELINES[name][1]
    try:
        return model.model_validate({k: v for k, v in options.items() if v is not None})
    except ValidationError as exc:
        raise validation_error(name, exc) from None


def make_baseline(name: str, config=None, *, client=None) -> Baseline:
    """Baseline ``name`` with ``config`` (default: its defaults); ``client`` (dask) is used by
    the baselines that parallelise (open3d-multiway)."""
    check_baseline_name(name)
    cls, model = BASELINES[name]
    config = config or model()
    if cls is Open3DMultiway:
        return Open3DMultiway(config, client=client)
    return cls(config)


__all__ = [
    "BASELINES",
    "ArrayScans",
    "Baseline",
    "BaselineResult",
    "KissICPBaseline",
    "KissICPConfig",
    "MultiwayConfig",
    "Open3DMultiway",
    "ScanSource",
    "SubsetScans",
    "baseline_config",
    "check_baseline_name",
    "make_baseline",
]
