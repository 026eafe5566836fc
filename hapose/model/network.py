"""The assembled network: encoder -> point attention -> top-S selection -> scan attention ->
pose decoder.

Every option of :class:`~hapose.model.config.ModelConfig` picks its modules here, at
construction; ``forward`` runs whatever was built.
"""

from __future__ import annotations

import torch
from torch import nn

from hapose.model.attention import AllScans, MeanPool, OthersOnly, TopS, transformer
from hapose.model.config import ModelConfig
from hapose.model.cross_scan import CrossScanEdges, NoCrossScan
from hapose.model.decoder import AbsoluteSteps, IncrementalSteps, NoDifference, PoseDecoder, SelectedDifference
from hapose.model.encoder import ScanEncoder


class HAPoseNet(nn.Module):
    """Window of scans in, their poses in the first scan's frame out.

    ``forward(points, reference=None)`` takes ``(B, W, M, C)`` float points, each scan in its
    own LiDAR frame (x y z in metres, unit normals, optional reflectance; W <= the training
    window) and, for a model with a denser cross-scan reference, ``(B, W, R, C)`` reference
    points (:class:`hapose.model.sampling.ScanSampler` gives both); it returns ``(B, W, 4, 4)``
    float32 ``T_first_k``, entry 0 exactly the identity.
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        ext, att = cfg.extensions, cfg.attention
        D = cfg.encoder.embed_dim
        self.window = cfg.window
        self.in_channels = cfg.in_channels
        self.reference_points = cfg.reference_points
        self.cross = CrossScanEdges(ext.cross_scan) if ext.cross_scan is not None else NoCrossScan()
        self.encoder = ScanEncoder(cfg.encoder, cfg.in_channels, norm=ext.encoder_norm, first_graph=ext.first_graph,
                                   extra_channels=self.cross.point_channels())
        self.point_attention = transformer(D, att.point_heads, att.point_ff, att.point_layers, att.dropout)
        self.pools = nn.ModuleList([TopS(att.top_s), *([MeanPool()] if ext.mean_pool else [])])
        n_sel = (att.top_s + int(ext.mean_pool)) * D + self.cross.pooled_channels()
        self.select = nn.Linear(n_sel, D) if n_sel > D else nn.Identity()
        self.scan_position = nn.Embedding(cfg.window, D)
        self.scan_attention = transformer(D, att.scan_heads, att.scan_ff, att.scan_layers, att.dropout)
        self.scan_mask = OthersOnly() if att.scan_attention == "masked" else AllScans()
        self.out_norm = nn.LayerNorm(D)
        self.steps = IncrementalSteps() if ext.decoder_steps == "incremental" else AbsoluteSteps()
        self.difference = SelectedDifference(ext.decoder_difference) if ext.decoder_difference else NoDifference()
        self.decoder = PoseDecoder(cfg.decoder, D, inputs=2 + self.difference.inputs)

    def scan_features(self, points: torch.Tensor, reference: torch.Tensor | None = None
                      ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, W, M, C)`` (and ``(B, W, R, C)``) -> ``(h, s)``, both ``(B, W, D)``: one vector
        per scan after stage 2, and the vectors of feature selection before it."""
        B, W, M, _ = points.shape
        if W > self.window:
            raise ValueError(f"window of {W} scans exceeds the training window {self.window}")
        if self.reference_points and reference is None:
            raise ValueError(
                f"the model reads a cross-scan reference of {self.reference_points} points a scan; "
                "pass reference (hapose.model.ScanSampler samples it)"
            )
        x = points.reshape(B * W, M, -1)[..., : self.in_channels]
        ref = x if reference is None else reference.reshape(B * W, reference.shape[2], -1)[..., : self.in_channels]
        point_extra, pooled_extra = self.cross.features(x, ref, W)
        x = self.point_attention(self.encoder(x, point_extra))
        s = self.select(torch.cat([pool(x) for pool in self.pools] + pooled_extra, dim=-1)).reshape(B, W, -1)
        g = s + self.scan_position(torch.arange(W, device=points.device))
        h = self.out_norm(self.scan_attention(g, mask=self.scan_mask(W, points.device)))
        return h, s

    def forward(self, points: torch.Tensor, reference: torch.Tensor | None = None) -> torch.Tensor:
        B, W = points.shape[:2]
        first = torch.eye(4, device=points.device).expand(B, 1, 4, 4)
        if W == 1:
            return first.clone()
        h, s = self.scan_features(points, reference)
        extra = self.difference(s[:, 1:], self.steps.references(s))
        return self.steps.compose(first, self.decoder(h[:, 1:], self.steps.references(h), *extra))
