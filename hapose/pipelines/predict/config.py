"""What ``hapose predict`` and :class:`hapose.PoseEstimator` are told: :class:`PredictConfig`,
and where it comes from (a YAML ``predict:`` section, the command line's options, ``--set``)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, cast, get_args

from pydantic import Field, ValidationError

from hapose.config import (
    StrictModel,
    apply_set_options,
    load_yaml_mapping,
    parse_set_options,
    set_option_error,
    validation_error,
)
from hapose.errors import ConfigError
from hapose.registration.refine import RefineConfig

if TYPE_CHECKING:
    from hapose.model import ModelConfig

#: How window estimates become one trajectory (:data:`hapose.trajectories.STITCHERS`).
Stitch = Literal["chain", "graph"]
STITCHES: tuple[str, ...] = get_args(Stitch)
#: What ``--refine`` takes: the network alone, or ICP and a pose graph over the drive.
REFINEMENTS = ("none", "icp")
#: Sections a YAML file may hold beside ``predict:`` (``hapose preprocess`` and ``train`` read them).
OTHER_SECTIONS = ("preprocess", "model", "train")


class PredictConfig(StrictModel):
    """How a drive is cut into windows and run, resolved against the checkpoint
    (:meth:`resolve`); ``run.json`` records it.

    Attributes:
        window: W, scans per window, 2 to the training window (None: the training window).
        stride: S between window starts, 1 to W - 1 (None: W - 1, one shared scan).
        batch_size: windows per forward pass.
        device: ``auto``, ``cpu`` or ``cuda`` (:func:`hapose.model.resolve_device`).
        stitch: ``chain`` or ``graph`` (:data:`hapose.trajectories.STITCHERS`).
        seed: the point-sampling seed.
        passes: network passes over each window, whose poses are averaged (test-time
            augmentation): pass k reads point sample k // 2, mirrored left to right when k is
            odd (:meth:`~hapose.model.SampledScans.mirrored`). 1: one pass, the sample of ``seed``.
        refine: geometric refinement of the network's trajectory (``--refine icp``,
            :mod:`hapose.registration.refine`); None: the network alone.
    """

    window: int | None = None
    stride: int | None = None
    batch_size: int = Field(16, ge=1)
    device: str = "auto"
    stitch: Stitch = "chain"
    seed: int = 0
    passes: int = 1
    refine: RefineConfig | None = None

    @property
    def samples(self) -> int:
        """Point samples of each scan the passes read (:func:`samples_for`)."""
        return samples_for(self.passes)

    def resolve(self, model: ModelConfig) -> PredictConfig:
        """The same with window and stride decided for a network of config ``model``.

        Raises:
            ConfigError: a window the checkpoint cannot take, a stride that leaves a gap, or
                passes outside 1-64.
        """
        W = model.window if self.window is None else self.window
        if not 2 <= W <= model.window:
            raise ConfigError(
                f"--window {W}: the checkpoint was trained on windows of {model.window}; use 2 to {model.window}"
            )
        S = W - 1 if self.stride is None else self.stride
        if not 1 <= S <= W - 1:
            raise ConfigError(
                f"--stride {S}: consecutive windows must share a scan; use 1 to {W - 1} for windows of {W}"
            )
        if not 1 <= self.passes <= 64:
            raise ConfigError(f"--passes {self.passes}: use 1 to 64 network passes a window")
        return self.model_copy(update={"window": W, "stride": S})


def samples_for(passes: int) -> int:
    """Point samples of each scan that ``passes`` network passes read: ``ceil(passes / 2)`` (a
    sample, then its mirror)."""
    return -(-passes // 2)


def check_stitch(stitch: str) -> Stitch:
    """``stitch`` as a :data:`Stitch`.

    Raises:
        ConfigError: not one of :data:`STITCHES`.
    """
    if stitch not in STITCHES:
        raise ConfigError(f"--stitch {stitch!r}: expected {' or '.join(STITCHES)}")
    return cast(Stitch, stitch)


def predict_config(options: dict[str, Any] | None = None, *, refine: str | None = None,
                   config_file: str | Path | None = None, set_options: Sequence[str] = (),
                   loops: str | None = None) -> PredictConfig:
    """A :class:`PredictConfig` from, in this order (a later one wins): its defaults, the
    ``predict:`` section of ``config_file`` (or the whole file when it has none), ``options``
    (the command line's options that were given), ``refine`` and ``--set KEY=VALUE`` items.

    Args:
        options: fields of :class:`PredictConfig` (``window``, ``stitch``, ...).
        refine: ``icp`` turns the refinement on (with the file's ``refine:`` settings, if any),
            ``none`` off; None leaves the file's choice.
        config_file: a YAML file; its ``refine:`` section sets :class:`RefineConfig`.
        set_options: ``section.key=value`` items (``refine.max_distance=0.8``; a key under
            ``refine`` turns the refinement on with its defaults for the rest).
        loops: ``on`` or ``off``: the refinement's loop closure (``refine.loops.enabled``), over
            the file's; None leaves it. It needs the refinement on.

    Raises:
        ConfigError: a file that is not YAML or holds unknown keys or bad values, an unknown
            ``--set`` key or a value it cannot take (one line naming the file or the item), an
            unknown stitching or refinement.
    """
    if refine is not None and refine not in REFINEMENTS:
        raise ConfigError(f"--refine {refine!r}: expected {' or '.join(REFINEMENTS)}")
    data: dict[str, Any] = {}
    source = "predict options"
    if config_file is not None:
        source = str(config_file)
        data = _predict_section(Path(config_file))
    for key, value in (options or {}).items():
        data[key] = check_stitch(value) if key == "stitch" else value
    if refine is not None:
        data["refine"] = None if refine == "none" else (data.get("refine") or {})
    if loops is not None and loops not in ("on", "off"):
        raise ConfigError(f"--loops {loops!r}: expected on or off")
    parsed = parse_set_options(list(set_options), PredictConfig)
    try:
        config = PredictConfig.model_validate(data)
    except ValidationError as exc:
        raise validation_error(source, exc) from None
    if parsed:
        try:
            config = PredictConfig.model_validate(apply_set_options(data, parsed))
        except ValidationError as exc:
            raise set_option_error(list(set_options), exc) from None
    if loops is not None:  # over the file's and --set's: the command line's own option
        if config.refine is None:
            raise ConfigError(f"--loops {loops} sets the refinement's loop closure: give --refine icp too")
        closure = config.refine.loops.model_copy(update={"enabled": loops == "on"})
        config = config.model_copy(update={"refine": config.refine.model_copy(update={"loops": closure})})
    return config


def _predict_section(path: Path) -> dict[str, Any]:
    """A file's ``predict:`` section (beside which only the other commands' sections may stand),
    or the whole file as the section when it has none.

    Raises:
        ConfigError: no such file, not YAML, another top-level section, a section of no keys.
    """
    if not path.is_file():
        what = "is a folder" if path.is_dir() else "does not exist"
        raise ConfigError(f"{path} {what}; expected a YAML file with a predict: section (docs/prediction.md)")
    data = load_yaml_mapping(path)
    if "predict" not in data:
        return data
    others = sorted(set(data) - {"predict", *OTHER_SECTIONS})
    if others:
        raise ConfigError(f"{path}: unknown section {others[0]}; expected predict (beside "
                          f"{', '.join(OTHER_SECTIONS)}, which other commands read)")
    if not isinstance(data["predict"], dict):
        raise ConfigError(f"{path}: predict must hold a mapping of config keys, found "
                          f"{type(data['predict']).__name__}")
    return dict(data["predict"])
