"""The assembled network: encoder -> point attention -> top-S selection -> scan attention ->
pose decoder."""

from __future__ import annotations

import torch
from torch import nn

from hapose.model.config import ModelConfig
from hapose.model.encoder import CrossScanEdges, ScanEncoder, reference_scans


def _transformer(dim: int, heads: int, ff: int, layers: int, dropout: float) -> nn.TransformerEncoder:
    layer = nn.TransformerEncoderLayer(
        d_model=dim, nhead=heads, dim_feedforward=ff, dropout=dropout, batch_first=True, norm_first=True
    )
    return nn.TransformerEncoder(layer, num_layers=layers, enable_nested_tensor=False)


def top_s_select(features: torch.Tensor, s: int) -> torch.Tensor:
    """The ``s`` largest values of each channel over the points.

    Args:
        features: ``(N, M, D)``.

    Returns:
        ``(N, s * D)``, for each channel its values in decreasing order; ``s = 1`` is max pooling.
    """
    top = features.topk(s, dim=1).values  # (N, s, D)
    return top.transpose(1, 2).reshape(features.shape[0], -1)


class PoseDecoder(nn.Module):
    """Two-stage MLP from (scan feature, reference-scan feature) to a rigid pose: the reference
    is the first scan (the pose in its frame) or, with ``decoder_steps: incremental``, the
    previous one (the step from it).

    Outputs 3 translation features and 6 (Gram-Schmidt) or 9 (Procrustes) rotation features; the
    last layer starts at the identity so an untrained network predicts no motion.
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        h1, h2 = cfg.decoder_hidden
        self.rotation = cfg.rotation
        self.translation_scale = cfg.translation_scale
        n_rot = 6 if cfg.rotation == "6d" else 9
        self.difference = cfg.decoder_difference
        self.difference_scale = cfg.difference_scale
        n_in = (3 if cfg.decoder_difference else 2) * cfg.embed_dim
        self.mlp = nn.Sequential(
            nn.Linear(n_in, h1), nn.LeakyReLU(0.2), nn.Linear(h1, h2), nn.LeakyReLU(0.2)
        )
        self.head = nn.Linear(h2, 3 + n_rot)
        with torch.no_grad():
            self.head.weight.mul_(0.01)
            self.head.bias.zero_()
            eye = torch.eye(3)[:, :2] if n_rot == 6 else torch.eye(3)
            self.head.bias[3:] = eye.reshape(-1)

    def forward(self, h: torch.Tensor, h_ref: torch.Tensor, difference: torch.Tensor | None = None) -> torch.Tensor:
        """``h``, ``h_ref``: ``(..., D)``; ``difference``: ``(..., D)`` the selected vectors' difference
        (with ``decoder_difference``) -> ``(..., 4, 4)`` poses of the scans in the reference frame."""
        import roma

        x = [h, h_ref]
        if self.difference:
            x.append(difference)
        out = self.head(self.mlp(torch.cat(x, dim=-1))).float()
        t = out[..., :3] * self.translation_scale
        if self.rotation == "6d":
            R = roma.special_gramschmidt(out[..., 3:].reshape(*out.shape[:-1], 3, 2))
        else:
            R = roma.special_procrustes(out[..., 3:].reshape(*out.shape[:-1], 3, 3))
        T = torch.zeros(*out.shape[:-1], 4, 4, dtype=out.dtype, device=out.device)
        T[..., :3, :3] = R
        T[..., :3, 3] = t
        T[..., 3, 3] = 1.0
        return T


class HAPoseNet(nn.Module):
    """Window of scans in, their poses in the first scan's frame out.

    ``forward(points)`` takes ``(B, W, M, C)`` float points, each scan in its own LiDAR frame
    (x y z in metres, unit normals, optional reflectance; W <= the training window) and returns
    ``(B, W, 4, 4)`` float32 ``T_velo1_velok``; entry 0 is exactly the identity.
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        D = cfg.embed_dim
        self.cross = None
        n_sel = (cfg.top_s + int(cfg.mean_pool)) * D
        if cfg.cross_scan != "none":
            self.cross = CrossScanEdges(cfg.cross_channels, cfg.cross_k, cfg.cross_scale)
            n_sel += 2 * cfg.cross_channels
        self.encoder = ScanEncoder(cfg, cfg.cross_channels if self.cross is not None else 0)
        self.point_attention = (
            _transformer(D, cfg.point_heads, cfg.point_ff, cfg.point_layers, cfg.dropout) if cfg.point_layers else nn.Identity()
        )
        self.select = nn.Linear(n_sel, D) if n_sel > D else nn.Identity()
        self.scan_position = nn.Embedding(cfg.window, D)
        self.scan_attention = _transformer(D, cfg.scan_heads, cfg.scan_ff, cfg.scan_layers, cfg.dropout)
        self.out_norm = nn.LayerNorm(D)
        self.decoder = PoseDecoder(cfg)

    def scan_features(self, points: torch.Tensor, selected: bool = False):
        """``(B, W, M, C)`` -> ``(B, W, D)``: one vector per scan after stage 2 (and, with
        ``selected``, also the vectors of feature selection, before stage 2)."""
        B, W, M, C = points.shape
        if W > self.cfg.window:
            raise ValueError(f"window of {W} scans exceeds the training window {self.cfg.window}")
        x = points.reshape(B * W, M, C)[..., : self.cfg.in_channels]
        cross = None
        if self.cross is not None:
            # each point's nearest points in its reference scan (all of that scan's rows; its own
            # input is its first num_points of them)
            full = x
            x = x[:, : self.cfg.num_points] if self.cfg.cross_points else x
            ref = reference_scans(B * W, W, self.cfg.cross_scan, points.device)
            cross = self.cross(x[..., :3], x[..., 3:6], ref, full[..., :3], full[..., 3:6])  # (N, c, M)
        x = self.point_attention(self.encoder(x, cross))
        parts = [top_s_select(x, self.cfg.top_s)]
        if self.cfg.mean_pool:
            parts.append(x.mean(dim=1))
        if cross is not None:
            # also straight into the scan's vector, past the encoder's norms: what the residuals
            # of all its points share is the motion (max for the extremes, mean for a sum over
            # the points, as a least-squares fit of the residuals is)
            parts += [cross.max(dim=-1).values, cross.mean(dim=-1)]
        s = self.select(torch.cat(parts, dim=-1)).reshape(B, W, -1)
        g = s + self.scan_position(torch.arange(W, device=points.device))
        mask = None
        if self.cfg.scan_attention == "masked":
            # True = may not attend: a scan attends to the other scans only.
            mask = torch.eye(W, dtype=torch.bool, device=points.device)
        h = self.out_norm(self.scan_attention(g, mask=mask))
        return (h, s) if selected else h

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        B, W = points.shape[:2]
        eye = torch.eye(4, device=points.device).expand(B, 1, 4, 4)
        if W == 1:
            return eye.clone()
        h, s = self.scan_features(points, selected=True)
        incremental = self.cfg.decoder_steps == "incremental"
        h_ref = h[:, :-1] if incremental else h[:, :1].expand(B, W - 1, h.shape[-1])
        s_ref = s[:, :-1] if incremental else s[:, :1]
        diff = None
        if self.cfg.decoder_difference:
            # the change relative to the reference scan's vector (its rms over the channels), so
            # that the speed it carries keeps its magnitude (a norm of the difference would remove it)
            rms = s_ref.pow(2).mean(dim=-1, keepdim=True).sqrt().clamp_min(1e-6)
            diff = (s[:, 1:] - s_ref) / rms * self.cfg.difference_scale
        rest = self.decoder(h[:, 1:], h_ref, diff)
        if incremental:
            # T_velo1_velok = T_velo1_velo(k-1) @ T_velo(k-1)_velok
            poses = [eye[:, 0]]
            for k in range(W - 1):
                poses.append(poses[-1] @ rest[:, k])
            return torch.stack(poses, dim=1)
        return torch.cat([eye, rest], dim=1)
