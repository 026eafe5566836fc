"""The preprocessing config: every parameter of every step, validated before work starts."""

from __future__ import annotations

from typing import Final, Literal

from pydantic import Field, model_serializer, model_validator

from hapose.config import StrictModel


class CropConfig(StrictModel):
    """Range crop on the 3D distance to the sensor, in metres."""

    min_range: float = Field(0.0, ge=0.0)
    max_range: float | None = Field(None, gt=0.0, description="None keeps every far point")

    @model_validator(mode="after")
    def _ordered(self) -> CropConfig:
        if self.max_range is not None and self.max_range <= self.min_range:
            raise ValueError("max_range must be larger than min_range")
        return self


class CorrectionConfig(StrictModel):
    """KITTI's vertical-angle calibration fix (IMLS-SLAM, KISS-ICP)."""

    kitti_vertical_angle: bool = False
    angle_deg: float = 0.205


class VoxelConfig(StrictModel):
    """Voxel downsampling; ``size`` in metres, ``None`` disables the step."""

    size: float | None = Field(0.05, gt=0.0)


class GroundConfig(StrictModel):
    """RANSAC ground-plane removal with Open3D ``segment_plane``.

    Candidates are the points below ``max_height`` (sensor frame z, m), of which RANSAC sees a
    seeded random subset of at most ``max_candidates`` (a plane needs no more, and the step's cost
    then stays bounded however many points a fine voxel size leaves); a plane is accepted as ground
    only when its normal is within ``max_tilt_deg`` of the sensor's z axis. The points within
    ``distance_threshold`` of the accepted plane are removed from the whole scan.

    The network never sees the ground, but ICP needs it (it fixes height, roll and pitch): with
    ``keep_points`` above 0 the removed points are kept too, with normals of their own, in a
    store's ``ground_points`` array (a uniform subsample above ``keep_points``), which
    ``hapose predict --refine icp`` registers beside the scan's points.
    """

    enabled: bool = True
    distance_threshold: float = Field(0.05, gt=0.0)
    ransac_n: int = Field(3, ge=3)
    num_iterations: int = Field(1000, ge=1)
    max_height: float = -1.0
    max_tilt_deg: float = Field(10.0, gt=0.0, le=90.0)
    max_candidates: int | None = Field(10_000, ge=3, description="None fits on every candidate")
    keep_points: int = Field(
        0, ge=0, description="removed ground points kept per scan for --refine icp (subsampled above); 0 keeps none"
    )

    @model_serializer(mode="wrap")
    def _keep_points_only_when_set(self, handler):
        # As padding.min_points: a store (and a checkpoint) of the default keeps its fingerprint.
        data = handler(self)
        if self.keep_points == 0:
            data.pop("keep_points", None)
        return data


NORMALS_METHOD_DEFAULT: Final = "open3d"


class NormalsConfig(StrictModel):
    """Normal estimation (hybrid radius / kNN search), oriented towards the sensor.

    ``method`` is the order in which Open3D's search sees the points
    (:func:`~hapose.preprocess.steps.estimate_normals`): ``open3d`` as the voxel step leaves them,
    ``open3d-zorder`` along a Z-order curve: the same neighbourhoods and the same normals, found
    faster on scans as large as the paper preset's (``experiments/2026-12-17-normals-speed/``,
    which is why ``paper.yaml`` uses it). The default is ``open3d``, what every store written before
    the field holds; at the default the field is left out of the dump, so those stores' config and
    fingerprints stay what they were. It counts like any other field: a store of one method is not
    resumed with the other, and a model trained on one is refused a store of the other.
    """

    radius: float = Field(0.5, gt=0.0)
    max_nn: int = Field(30, ge=3)
    method: Literal["open3d", "open3d-zorder"] = NORMALS_METHOD_DEFAULT

    @model_serializer(mode="wrap")
    def _method_only_when_set(self, handler):
        # As padding.min_points: a store (and a checkpoint) of the default keeps its fingerprint.
        data = handler(self)
        if self.method == NORMALS_METHOD_DEFAULT:
            data.pop("method", None)
        return data


MIN_POINTS_DEFAULT = 256


class PaddingConfig(StrictModel):
    """Deterministic padding to ``max_points`` (P_max), and the fewest points a usable scan keeps.

    Above P_max a random subsample seeded by (``seed``, frame id) is kept; below it, zero rows
    follow the valid points and the store records the valid count.

    A scan left with fewer than ``min_points`` points after every step (all NaN, all inside the
    crop, all ground) holds no geometry to register: it is an error, or with ``--skip-bad-scans``
    a missing scan (``scan_ok`` false, its reason in the sequence's ``missing_reasons``) that
    training skips and prediction interpolates. The models sample their M input points with
    replacement, so a scan of fewer than M points still fills the input, with repeats; what it
    must have is enough distinct points for the encoder's kNN graph (k = 12 in the cpu presets,
    20 in the paper's) and for normals, so the floor is 32. The default, 256, is the cpu presets'
    M (no repeats there) and far below what any KITTI scan keeps after the presets (thousands).
    A scan that fills P_max is usable whatever ``min_points`` (:attr:`usable_points`).
    """

    max_points: int = Field(80_000, ge=1)
    min_points: int = Field(MIN_POINTS_DEFAULT, ge=32)
    seed: int = Field(0, ge=0)

    @property
    def usable_points(self) -> int:
        """The fewest valid points a stored scan may have: ``min(min_points, max_points)``."""
        return min(self.min_points, self.max_points)

    @model_serializer(mode="wrap")
    def _min_points_only_when_set(self, handler):
        # At its default, min_points is left out of the dump, so a store's preprocess_config and
        # config_fingerprint (and the fingerprints checkpoints record) are those of the same store
        # written before the field existed; its scans are the same bytes when none fell short.
        data = handler(self)
        if self.min_points == MIN_POINTS_DEFAULT:
            data.pop("min_points", None)
        return data


class StoreLayoutConfig(StrictModel):
    """How scans are laid out in zarr: one scan per chunk, ``scans_per_shard`` per shard."""

    scans_per_shard: int = Field(16, ge=1)
    codec: Literal["zstd", "blosc-zstd", "blosc-lz4"] = "zstd"
    level: int = Field(3, ge=0, le=22)


class PreprocessConfig(StrictModel):
    """All parameters of ``hapose preprocess``."""

    crop: CropConfig = CropConfig()
    correction: CorrectionConfig = CorrectionConfig()
    voxel: VoxelConfig = VoxelConfig()
    ground: GroundConfig = GroundConfig()
    normals: NormalsConfig = NormalsConfig()
    padding: PaddingConfig = PaddingConfig()
    store: StoreLayoutConfig = StoreLayoutConfig()

    def for_drive(self, kitti_correction: bool) -> PreprocessConfig:
        """The steps a drive's scans go through: this config, without KITTI's vertical-angle fix
        for a drive that is not KITTI's own HDL-64 data (``kitti_correction`` false)."""
        if kitti_correction or not self.correction.kitti_vertical_angle:
            return self
        correction = self.correction.model_copy(update={"kitti_vertical_angle": False})
        return self.model_copy(update={"correction": correction})


def load_preprocess_config(name_or_path: str = "fast") -> PreprocessConfig:
    """Read the ``preprocess`` section of a preset (``paper``, ``fast``) or YAML file.

    Raises:
        ConfigError: a name that is no preprocessing preset (a training preset is named as one,
            with the command it belongs to), an unknown key or a bad value.
    """
    from hapose.config import load_section

    return load_section(PreprocessConfig, name_or_path, section="preprocess", kind="preprocess")



#: Steps whose parameters count only while the step is on: (its switch, its section).
_SWITCHED = (("correction.kitti_vertical_angle", "correction."), ("ground.enabled", "ground."))


def _model_input_fields(config: dict) -> dict[str, object]:
    from pydantic import ValidationError

    try:
        config = PreprocessConfig.model_validate(config).model_dump(mode="json")
    except ValidationError:
        pass  # a newer hapose's config: compared as it is

    from hapose.config import flatten

    # normals.method only orders the neighbour search (the neighbourhoods, so the normals, are the
    # same: docs/store.md, "Normals methods"); a model reads a store of either method
    # ground.keep_points only keeps the removed ground beside the points, for the refinement
    return {k: v for k, v in flatten(config).items()
            if not k.startswith("store.") and k not in ("padding.seed", "normals.method", "ground.keep_points")}


def model_input_differences(old: dict, new: dict) -> dict[str, tuple]:
    """The fields a trained model depends on in which two preprocessing configs differ.

    Those are every parameter that changes the points stored for a scan: crop, KITTI correction,
    voxel, ground removal, normals and P_max (``padding.max_points``). Not compared: the store's
    layout (``store.*``: chunking and codec change no value), the seed of the subsample above
    P_max (another draw of the same points), ``normals.method`` (the same normals, found faster),
    ``ground.keep_points`` (the removed ground, kept beside the points for the refinement), and
    the parameters of a step that is off on either side (then only its switch,
    ``correction.kitti_vertical_angle`` or ``ground.enabled``, counts).

    Args:
        old, new: configs as a store or a checkpoint records them (``model_dump(mode="json")``);
            one written before a field existed gets that field's default.

    Returns:
        ``{dotted name: (old value, new value)}``, sorted by name; ``"<unset>"`` for a field one
        side does not have.
    """
    a, b = _model_input_fields(old), _model_input_fields(new)
    for switch, section in _SWITCHED:
        if not (a.get(switch, True) and b.get(switch, True)):
            a = {k: v for k, v in a.items() if not k.startswith(section) or k == switch}
            b = {k: v for k, v in b.items() if not k.startswith(section) or k == switch}
    return {
        k: (a.get(k, "<unset>"), b.get(k, "<unset>"))
        for k in sorted(set(a) | set(b))
        if a.get(k, "<unset>") != b.get(k, "<unset>")
    }


def preset_for(config: dict) -> str | None:
    """The first preprocessing preset (by name) that preprocesses as ``config`` does
    (:func:`model_input_differences` finds nothing), or None."""
    from hapose.config import PRESET_DIR, load_yaml_mapping

    for path in sorted(PRESET_DIR.glob("*.yaml")):
        data = load_yaml_mapping(path)
        if isinstance(data.get("preprocess"), dict) and not model_input_differences(config, data["preprocess"]):
            return path.stem
    return None
