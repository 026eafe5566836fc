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
        cross_scan: ``none`` (the paper: a scan's points meet no other scan's before its vector
            is selected), ``previous`` or ``first``: join to each point's input features those of
            :class:`~hapose.model.encoder.CrossScanEdges`, its ``cross_k`` nearest points in the
            previous scan of the window (the first scan: in itself) or in the first scan, as
            offsets and point-to-plane residuals over ``cross_scale`` m, lifted to
            ``cross_channels``; max- and mean-pooled over the points, they also join the scan's
            vector after feature selection. Not in the paper.
        cross_points: the reference scan's points for ``cross_scan``: 0, its M sampled points;
            R > M, every scan is sampled to R points, the first M of which are its own input and
            all R the reference its successors look into (nearest-neighbour residuals to a denser
            reference resolve a smaller motion).
        dgcnn_channels: output widths of the EdgeConv layers (their outputs are concatenated).
        embed_dim: width of the per-point embeddings and of both attention stages.
        point_heads, point_layers, point_ff: stage 1, self-attention among a scan's points.
        top_s: S, the top-S values per channel kept by feature selection (1 = max pooling).
        mean_pool: join the mean of each channel over the points to the top-S values (a sum over
            the points, as a least-squares fit of residuals needs; max pooling keeps extremes).
        scan_heads, scan_layers, scan_ff: stage 2, attention across the scans of a window.
        scan_attention: ``masked`` lets a scan attend only to the others (the paper's A_kl is
            defined for k != l); ``full`` lets it attend to itself too.
        decoder_hidden: widths of the two-stage MLP decoder.
        decoder_difference: also give the decoder the difference of the two scans' selected
            vectors (before stage 2) over the root mean square of the first one's, times
            ``difference_scale``: the motion signal with its magnitude, zero for a stopped car,
            which the concatenated pair leaves the MLP to find under what the scenes look like.
        difference_scale: that factor (a relative change of 1 / scale comes in at unit scale).
        decoder_steps: ``absolute``, the decoder maps (scan k, scan 1) to scan k's pose in scan
            1's frame (the paper); ``incremental``, it maps (scan k, scan k - 1) to the step
            ``T_{k-1,k}`` and the poses are their products along the window.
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
    cross_scan: Literal["none", "previous", "first"] = "none"
    cross_k: int = Field(4, ge=1)
    cross_channels: int = Field(32, ge=1)
    cross_scale: float = Field(2.0, gt=0)
    cross_points: int = Field(0, ge=0)
    dgcnn_channels: tuple[int, ...] = (64, 64, 128, 256)
    embed_dim: int = Field(256, ge=8)
    point_heads: int = Field(4, ge=1)
    point_layers: int = Field(4, ge=0)
    point_ff: int = Field(512, ge=8)
    mean_pool: bool = False
    top_s: int = Field(1, ge=1)
    scan_heads: int = Field(4, ge=1)
    scan_layers: int = Field(4, ge=1)
    scan_ff: int = Field(512, ge=8)
    scan_attention: Literal["masked", "full"] = "masked"
    decoder_hidden: tuple[int, int] = (256, 128)
    decoder_difference: bool = False
    difference_scale: float = Field(10.0, gt=0)
    decoder_steps: Literal["absolute", "incremental"] = "absolute"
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
        if self.cross_k > self.num_points:
            raise ValueError(f"cross_k {self.cross_k} exceeds num_points {self.num_points}")
        if self.cross_points and self.cross_points < self.num_points:
            raise ValueError(f"cross_points {self.cross_points} is fewer than num_points {self.num_points}")
        if self.top_s > self.num_points:
            raise ValueError(f"top_s {self.top_s} exceeds num_points {self.num_points}")
        if not self.dgcnn_channels:
            raise ValueError("dgcnn_channels needs at least one EdgeConv layer")
        return self

    @property
    def in_channels(self) -> int:
        """Channels read from the store: x y z nx ny nz (+ reflectance)."""
        return 7 if self.use_reflectance else 6

    @property
    def sampled_points(self) -> int:
        """Points sampled per scan for the network's input: M, or ``cross_points`` when the
        cross-scan reference is denser (the first M are the scan's own)."""
        if self.cross_scan != "none" and self.cross_points:
            return self.cross_points
        return self.num_points
