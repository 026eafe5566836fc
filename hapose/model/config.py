"""The network's contract: its input sampling, its sizes, and the options beyond the paper.

``ModelConfig`` has one section per part of the network (``sampling``, ``encoder``,
``attention``, ``decoder``) and an ``extensions`` section for what the seed paper does not have,
each extension off by default. Every size is configurable. Checkpoints written before the
sections existed hold a flat config; :func:`from_flat_config` translates it.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from hapose.config import StrictModel


class SamplingConfig(StrictModel):
    """How a scan's points are drawn for the network: part of its input, so training and
    prediction sample alike (:mod:`hapose.model.sampling`).

    Attributes:
        num_points: M, points per scan.
        method: ``random``, uniformly from the scan's valid rows; ``farthest``, farthest-point
            sampling over a random pool of ``pool * M`` of them, evenly spread in space;
            ``voxel``, the means of the occupied cells of a ``voxel`` m grid fixed to the sensor,
            M of them chosen by a fixed priority of the cell (no randomness: a stopped car's scans
            give the same points).
        pool: the pool factor of ``farthest``.
        voxel: the cell edge (m) of ``voxel``.
        max_range: sample from the rows nearer than this to the sensor (m), or the M nearest
            where fewer lie that near; None samples from the whole scan.
    """

    num_points: int = Field(1024, ge=8)
    method: Literal["random", "farthest", "voxel"] = "random"
    pool: int = Field(4, ge=1)
    voxel: float = Field(3.0, gt=0)
    max_range: float | None = Field(None, gt=0)


class EncoderConfig(StrictModel):
    """The per-scan encoder (:class:`hapose.model.encoder.ScanEncoder`).

    Attributes:
        use_reflectance: feed reflectance with the normals to the lifting convolutions.
        xyz_scale: metres per network unit for coordinates (xyz is divided by it).
        normal_lift: widths of the two 1x1 convolutions lifting the normals.
        k: neighbours of the dynamic kNN graph of every EdgeConv layer.
        channels: output widths of the EdgeConv layers (their outputs are concatenated).
        embed_dim: width of the per-point embeddings, kept by both attention stages.
    """

    use_reflectance: bool = False
    xyz_scale: float = Field(20.0, gt=0)
    normal_lift: tuple[int, int] = (32, 64)
    k: int = Field(20, ge=1)
    channels: tuple[int, ...] = Field((64, 64, 128, 256), min_length=1)
    embed_dim: int = Field(256, ge=8)


class AttentionConfig(StrictModel):
    """The two attention stages and the feature selection between them.

    Attributes:
        point_heads, point_layers, point_ff: stage 1, self-attention among a scan's points.
        top_s: S, the top-S values per channel kept by feature selection (1 = max pooling).
        scan_heads, scan_layers, scan_ff: stage 2, attention across the scans of a window.
        scan_attention: ``masked`` lets a scan attend only to the others (the paper's A_kl is
            defined for k != l); ``full`` lets it attend to itself too.
        dropout: dropout in both stages.
    """

    point_heads: int = Field(4, ge=1)
    point_layers: int = Field(4, ge=0)
    point_ff: int = Field(512, ge=8)
    top_s: int = Field(1, ge=1)
    scan_heads: int = Field(4, ge=1)
    scan_layers: int = Field(4, ge=1)
    scan_ff: int = Field(512, ge=8)
    scan_attention: Literal["masked", "full"] = "masked"
    dropout: float = Field(0.0, ge=0.0, lt=1.0)


class DecoderConfig(StrictModel):
    """The MLP decoder from a pair of scan vectors to a rigid pose.

    Attributes:
        hidden: widths of its two hidden layers.
        rotation: ``6d`` (Gram-Schmidt, ``roma.special_gramschmidt``) or ``9d``
            (``roma.special_procrustes``).
        translation_scale: metres per unit of its translation output.
    """

    hidden: tuple[int, int] = (256, 128)
    rotation: Literal["6d", "9d"] = "6d"
    translation_scale: float = Field(1.0, gt=0)


class CrossScanConfig(StrictModel):
    """Cross-scan edges (:class:`hapose.model.cross_scan.CrossScanEdges`): each point's ``k``
    nearest points in its reference scan, as offsets and point-to-plane residuals over
    ``scale`` m, lifted to ``channels`` and joined to its input features; max- and mean-pooled
    over the points, they also join the scan's vector after feature selection.

    Attributes:
        reference: ``previous`` (scan k looks into scan k - 1; the first scan into itself) or
            ``first`` (every scan into the window's first).
        k, channels, scale: neighbours, output width, metres per unit of the offsets.
        reference_points: R, the reference scan's points: 0 uses its M sampled input points; R > M
            samples every scan also to R points (a sampling whose first M are its input) that its
            successors look into (residuals to a denser reference resolve a smaller motion).
    """

    reference: Literal["previous", "first"] = "previous"
    k: int = Field(4, ge=1)
    channels: int = Field(32, ge=1)
    scale: float = Field(2.0, gt=0)
    reference_points: int = Field(0, ge=0)


class DifferenceConfig(StrictModel):
    """Give the decoder also the difference of the two scans' selected vectors (before stage
    2) over the root mean square of the reference one's, times ``scale``: the motion signal with
    its magnitude, zero for a stopped car."""

    scale: float = Field(10.0, gt=0)


class ExtensionsConfig(StrictModel):
    """What hapose adds to the seed paper's network; the defaults are the paper's.

    Attributes:
        cross_scan: cross-scan edges (:class:`CrossScanConfig`); None (the paper) lets a scan's
            points meet no other scan's before its vector is selected.
        mean_pool: join the mean of each channel over the points to the top-S values (a sum over
            the points, as a least-squares fit of residuals needs; max pooling keeps extremes).
        decoder_steps: ``absolute``, the decoder maps (scan k, scan 0) to scan k's pose in the
            frame of the window's first scan, scan 0 (the paper); ``incremental``, it maps
            (scan k, scan k - 1) to the step ``T_{k-1}_k`` and the poses are their products along
            the window (scans are numbered 0 to W - 1).
        decoder_difference: the selected vectors' difference as a third decoder input
            (:class:`DifferenceConfig`); None is off.
        first_graph: what the first EdgeConv layer's kNN graph is built on: ``features``, the
            joined input (xyz over ``xyz_scale`` and the lifted normals, whose channels outweigh
            the 3 of xyz: neighbours there are points of alike normals, wherever they lie), or
            ``xyz``, DGCNN's own first graph of spatial neighbours. Later layers always use their
            input features (the dynamic graph).
        encoder_norm: the encoder's normalisation after each convolution: ``group`` (GroupNorm
            over a channel group and all the points of a scan; DGCNN's BatchNorm would depend on
            the batch), ``point`` (LayerNorm over the channels of each point alone) or ``none``.
    """

    cross_scan: CrossScanConfig | None = None
    mean_pool: bool = False
    decoder_steps: Literal["absolute", "incremental"] = "absolute"
    decoder_difference: DifferenceConfig | None = None
    first_graph: Literal["features", "xyz"] = "features"
    encoder_norm: Literal["group", "point", "none"] = "group"


class ModelConfig(StrictModel):
    """The hierarchical-attention pose network.

    Attributes:
        window: W, scans per window at training; inference accepts any length up to W.
        sampling, encoder, attention, decoder: the parts of the network.
        extensions: options beyond the paper, each off by default.
    """

    window: int = Field(10, ge=2)
    sampling: SamplingConfig = SamplingConfig()
    encoder: EncoderConfig = EncoderConfig()
    attention: AttentionConfig = AttentionConfig()
    decoder: DecoderConfig = DecoderConfig()
    extensions: ExtensionsConfig = ExtensionsConfig()

    @model_validator(mode="after")
    def _check(self) -> ModelConfig:
        M, D = self.sampling.num_points, self.encoder.embed_dim
        for heads, name in ((self.attention.point_heads, "point_heads"), (self.attention.scan_heads, "scan_heads")):
            if D % heads:
                raise ValueError(f"encoder.embed_dim {D} is not divisible by attention.{name} {heads}")
        if self.encoder.k >= M:
            raise ValueError(f"encoder.k {self.encoder.k} must be smaller than sampling.num_points {M}")
        if self.attention.top_s > M:
            raise ValueError(f"attention.top_s {self.attention.top_s} exceeds sampling.num_points {M}")
        cross = self.extensions.cross_scan
        if cross is not None:
            if cross.k > M:
                raise ValueError(f"extensions.cross_scan.k {cross.k} exceeds sampling.num_points {M}")
            if cross.reference_points and cross.reference_points < M:
                raise ValueError(
                    f"extensions.cross_scan.reference_points {cross.reference_points} is fewer than "
                    f"sampling.num_points {M}"
                )
        return self

    @property
    def in_channels(self) -> int:
        """Channels read from the store: x y z nx ny nz (+ reflectance)."""
        return 7 if self.encoder.use_reflectance else 6

    @property
    def reference_points(self) -> int:
        """R, the points of a scan's denser cross-scan reference; 0 when the model reads none
        beyond its M input points (no cross-scan edges, or a reference of R <= M)."""
        cross = self.extensions.cross_scan
        R = cross.reference_points if cross is not None else 0
        return R if R > self.sampling.num_points else 0


# The flat config of checkpoints written before the sections: old key -> (section, new key).
_FLAT_KEYS = {
    "num_points": ("sampling", "num_points"),
    "sampling": ("sampling", "method"),
    "sampling_pool": ("sampling", "pool"),
    "sampling_voxel": ("sampling", "voxel"),
    "sample_range": ("sampling", "max_range"),
    "use_reflectance": ("encoder", "use_reflectance"),
    "xyz_scale": ("encoder", "xyz_scale"),
    "normal_lift": ("encoder", "normal_lift"),
    "dgcnn_k": ("encoder", "k"),
    "dgcnn_channels": ("encoder", "channels"),
    "embed_dim": ("encoder", "embed_dim"),
    "point_heads": ("attention", "point_heads"),
    "point_layers": ("attention", "point_layers"),
    "point_ff": ("attention", "point_ff"),
    "top_s": ("attention", "top_s"),
    "scan_heads": ("attention", "scan_heads"),
    "scan_layers": ("attention", "scan_layers"),
    "scan_ff": ("attention", "scan_ff"),
    "scan_attention": ("attention", "scan_attention"),
    "dropout": ("attention", "dropout"),
    "decoder_hidden": ("decoder", "hidden"),
    "rotation": ("decoder", "rotation"),
    "translation_scale": ("decoder", "translation_scale"),
    "mean_pool": ("extensions", "mean_pool"),
    "decoder_steps": ("extensions", "decoder_steps"),
    "first_graph": ("extensions", "first_graph"),
    "encoder_norm": ("extensions", "encoder_norm"),
}
_FLAT_CROSS = {"cross_k": "k", "cross_channels": "channels", "cross_scale": "scale", "cross_points": "reference_points"}
_FLAT_ONLY = (
    set(_FLAT_KEYS) - {"sampling"} | set(_FLAT_CROSS) | {"cross_scan", "decoder_difference", "difference_scale"}
)


_SECTIONS = ("encoder", "attention", "decoder", "extensions")


def is_flat_config(data: dict) -> bool:
    """Whether a model config mapping is the flat one of checkpoints from before the sections
    (a ``sampling`` that is a method name, or any key that only the flat config had)."""
    return isinstance(data.get("sampling"), str) or any(k in data for k in _FLAT_ONLY)


def is_mixed_config(data: dict) -> bool:
    """Whether a model config mapping mixes flat keys with sections (neither form reads it)."""
    return is_flat_config(data) and (isinstance(data.get("sampling"), dict) or any(k in data for k in _SECTIONS))


def flat_key_hint(data: dict) -> str | None:
    """For a config mapping that uses a flat key: ``"model.KEY is now model.SECTION.NAME"``."""
    for key in data:
        if key in _FLAT_KEYS and not (key == "sampling" and isinstance(data[key], dict)):
            section, name = _FLAT_KEYS[key]
            return f"model.{key} is now model.{section}.{name}"
        if key in _FLAT_CROSS:
            return f"model.{key} is now model.extensions.cross_scan.{_FLAT_CROSS[key]}"
        if key in ("cross_scan", "decoder_difference", "difference_scale"):
            return f"model.{key} is now under model.extensions"
    return None


def from_flat_config(flat: dict) -> dict:
    """The sectioned mapping of a flat model config (checkpoints written before the sections).

    Every flat key maps to one sectioned key; ``cross_scan: none`` and
    ``decoder_difference: false`` become extensions set to None (off). A partial config (a
    ``--config`` file over a preset) maps only the keys it has. An unknown key is kept at the top
    level, so validation names it.
    """
    out: dict = {}
    cross: dict = {}
    for key, value in flat.items():
        if key in _FLAT_KEYS:
            section, name = _FLAT_KEYS[key]
            out.setdefault(section, {})[name] = value
        elif key in _FLAT_CROSS:
            cross[_FLAT_CROSS[key]] = value
        elif key not in ("cross_scan", "decoder_difference", "difference_scale"):
            out[key] = value
    ext = out.setdefault("extensions", {})
    if "cross_scan" in flat:
        ext["cross_scan"] = None if flat["cross_scan"] == "none" else {"reference": flat["cross_scan"], **cross}
    elif cross:  # a partial flat config: options of the cross-scan edges another config turns on
        ext["cross_scan"] = cross
    if "decoder_difference" in flat:
        on = flat["decoder_difference"]
        ext["decoder_difference"] = {"scale": flat.get("difference_scale", DifferenceConfig().scale)} if on else None
    elif "difference_scale" in flat:
        ext["decoder_difference"] = {"scale": flat["difference_scale"]}
    return out
