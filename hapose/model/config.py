"""Sizes and options of the network; every size is configurable."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from hapose.config import StrictModel


class ModelConfig(StrictModel):
    """The hierarchical-attention pose network.

    Attributes:
        num_points: M, points sampled per scan.
        sample_range: sample the M points from those nearer than this to the sensor (m), or
            the M nearest where fewer lie that near; None samples from the whole scan. Part of
            the model's input, so prediction samples alike.
        sampling: how the M points are drawn from a scan's valid ones (or from those within
            ``sample_range``): ``random``, uniformly; ``farthest``, farthest-point sampling over a
            random pool of ``sampling_pool * M`` of them, evenly spread in space; ``voxel``, the
            means of the occupied cells of a ``sampling_voxel`` m grid fixed to the sensor, M of
            them chosen by a fixed priority of the cell (no randomness: a stopped car's scans
            give the same points). Part of the model's input, so prediction samples alike.
        window: W, scans per window at training; inference accepts any length up to W.
        use_reflectance: feed reflectance with the normals to the lifting convolutions.
        xyz_scale: metres per network unit for coordinates (xyz is divided by it).
        normal_lift: widths of the two 1x1 convolutions lifting the normals.
        dgcnn_k: neighbours of the dynamic kNN graph of every EdgeConv layer.
        first_graph: what the first EdgeConv layer's kNN graph is built on: ``features``, the
            joined input (xyz over ``xyz_scale`` and the lifted normals, whose 32-64 channels
            outweigh the 3 of xyz: neighbours there are points of alike normals, wherever they
            lie), or ``xyz``, DGCNN's own first graph of spatial neighbours. Later layers
            always use their input features (the dynamic graph).
        encoder_norm: the encoder's normalisation after each convolution: ``group`` (GroupNorm
            over a channel group and all the points of a scan), ``point`` (LayerNorm over the
            channels of each point alone) or ``none``.
        dgcnn_channels: output widths of the EdgeConv layers (their outputs are concatenated).
        embed_dim: width of the per-point embeddings and of both attention stages.
        point_heads, point_layers, point_ff: stage 1, self-attention among a scan's points.
        top_s: S, the top-S values per channel kept by feature selection (1 = max pooling).
        scan_heads, scan_layers, scan_ff: stage 2, attention across the scans of a window.
        scan_attention: ``masked`` lets a scan attend only to the others (the paper's A_kl is
            defined for k != l); ``full`` lets it attend to itself too.
        decoder_hidden: widths of the two-stage MLP decoder.
        decoder_difference: also give the decoder the difference of the two scans' selected
            vectors (before stage 2) over the root mean square of the first one's, times
            ``difference_scale``: the motion signal with its magnitude, zero for a stopped car,
            which the concatenated pair leaves the MLP to find under what the scenes look like.
        difference_scale: that factor (a relative change of 1 / scale comes in at unit scale).
        rotation: ``6d`` (Gram-Schmidt, ``roma.special_gramschmidt``) or ``9d``
            (``roma.special_procrustes``).
        translation_scale: metres per unit of the decoder's translation output.
        dropout: dropout in the attention stages.
    """

    num_points: int = Field(1024, ge=8)
    sample_range: float | None = Field(None, gt=0)
    sampling: Literal["random", "farthest", "voxel"] = "random"
    sampling_pool: int = Field(4, ge=1)
    sampling_voxel: float = Field(3.0, gt=0)
    window: int = Field(10, ge=2)
    use_reflectance: bool = False
    xyz_scale: float = Field(20.0, gt=0)
    normal_lift: tuple[int, int] = (32, 64)
    dgcnn_k: int = Field(20, ge=1)
    first_graph: Literal["features", "xyz"] = "features"
    encoder_norm: Literal["group", "point", "none"] = "group"
    dgcnn_channels: tuple[int, ...] = (64, 64, 128, 256)
    embed_dim: int = Field(256, ge=8)
    point_heads: int = Field(4, ge=1)
    point_layers: int = Field(4, ge=0)
    point_ff: int = Field(512, ge=8)
    top_s: int = Field(1, ge=1)
    scan_heads: int = Field(4, ge=1)
    scan_layers: int = Field(4, ge=1)
    scan_ff: int = Field(512, ge=8)
    scan_attention: Literal["masked", "full"] = "masked"
    decoder_hidden: tuple[int, int] = (256, 128)
    decoder_difference: bool = False
    difference_scale: float = Field(10.0, gt=0)
    rotation: Literal["6d", "9d"] = "6d"
    translation_scale: float = Field(1.0, gt=0)
    dropout: float = Field(0.0, ge=0.0, lt=1.0)

    @model_validator(mode="after")
    def _check(self) -> "ModelConfig":
        for heads, name in ((self.point_heads, "point_heads"), (self.scan_heads, "scan_heads")):
            if self.embed_dim % heads:
                raise ValueError(f"embed_dim {self.embed_dim} is not divisible by {name} {heads}")
        if self.dgcnn_k >= self.num_points:
            raise ValueError(f"dgcnn_k {self.dgcnn_k} must be smaller than num_points {self.num_points}")
        if self.top_s > self.num_points:
            raise ValueError(f"top_s {self.top_s} exceeds num_points {self.num_points}")
        if not self.dgcnn_channels:
            raise ValueError("dgcnn_channels needs at least one EdgeConv layer")
        return self

    @property
    def in_channels(self) -> int:
        """Channels read from the store: x y z nx ny nz (+ reflectance)."""
        return 7 if self.use_reflectance else 6
