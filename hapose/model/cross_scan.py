"""Cross-scan edges (an extension beyond the paper): each point's nearest points in its
reference scan, as offsets and point-to-plane residuals, and the module that lifts them."""

from __future__ import annotations

import torch
from torch import nn

from hapose.model.config import CrossScanConfig


def reference_scans(n_scans: int, window: int, mode: str, device: torch.device | None = None) -> torch.Tensor:
    """Index of each scan's reference scan among ``n_scans = B * window`` scans laid out window
    by window: ``previous`` (scan k looks at scan k - 1; the first at itself) or ``first``
    (every scan at the window's first)."""
    w = torch.arange(n_scans, device=device)
    start = w - w % window
    if mode == "first":
        return start
    return torch.maximum(w - 1, start)


def cross_edges(xyz: torch.Tensor, normals: torch.Tensor, ref: torch.Tensor, k: int, scale: float,
                ref_xyz: torch.Tensor | None = None, ref_normals: torch.Tensor | None = None) -> torch.Tensor:
    """Each point's ``k`` nearest points (in metres) of its reference scan, as edge vectors.

    For point ``p_i`` (normal ``n_i``) and its neighbours ``q_j`` (normals ``n_j``) in the
    reference scan, nearest first, the edge vector is ``[d, n_i . d, n_j . d, n_i, n_j]`` with
    ``d = (q_j - p_i) / scale``; ``n . d`` is ICP's point-to-plane residual.

    Args:
        xyz, normals: ``(N, M, 3)`` points (metres) and unit normals of N scans.
        ref: ``(N,)`` int64, each scan's reference scan.
        ref_xyz, ref_normals: ``(N, R, 3)``, the points the references are looked up in (default
            ``xyz`` and ``normals`` themselves; a denser sampling of the same scans).

    Returns:
        ``(N, M, k, 11)``.
    """
    N, M, _ = xyz.shape
    ref_xyz = xyz if ref_xyz is None else ref_xyz
    ref_normals = normals if ref_normals is None else ref_normals
    q, nq = ref_xyz[ref], ref_normals[ref]
    idx = torch.cdist(xyz, q).topk(k, dim=-1, largest=False).indices  # (N, M, k), nearest first
    flat = idx.reshape(N, M * k, 1).expand(N, M * k, 3)
    qj = torch.gather(q, 1, flat).reshape(N, M, k, 3)
    nj = torch.gather(nq, 1, flat).reshape(N, M, k, 3)
    ni = normals.unsqueeze(2).expand(N, M, k, 3)
    d = (qj - xyz.unsqueeze(2)) / scale
    return torch.cat([d, (ni * d).sum(-1, keepdim=True), (nj * d).sum(-1, keepdim=True), ni, nj], dim=-1)


class CrossScanEdges(nn.Module):
    """Per-point features from :func:`cross_edges`: a shared MLP over a point's ``k`` edges to its
    reference scan, kept in distance order and concatenated.

    Without it a scan's points never meet another scan's before max pooling, and its vector
    would have to carry where the scene lies, to a fraction of the spacing of the sampled points,
    for the decoder to read the motion from two such vectors. No normalisation: one over the
    points of a scan (GroupNorm) would subtract what all its points share, the motion, and divide
    out its magnitude, the speed.
    """

    def __init__(self, cfg: CrossScanConfig):
        super().__init__()
        self.k, self.scale, self.reference = cfg.k, cfg.scale, cfg.reference
        self.channels = cfg.channels
        c = cfg.channels
        self.mlp = nn.Sequential(nn.Conv1d(11 * cfg.k, c, 1), nn.LeakyReLU(0.2), nn.Conv1d(c, c, 1), nn.LeakyReLU(0.2))

    def forward(self, points: torch.Tensor, reference: torch.Tensor, window: int) -> torch.Tensor:
        """``points``: ``(B * W, M, C)`` the input scans, window by window (``window`` = W);
        ``reference``: ``(B * W, R, C)`` the rows each scan's successors look into ->
        ``(B * W, channels, M)``."""
        N, M, _ = points.shape
        ref = reference_scans(N, window, self.reference, points.device)
        edges = cross_edges(points[..., :3], points[..., 3:6], ref, self.k, self.scale, reference[..., :3],
                            reference[..., 3:6])
        return self.mlp(edges.reshape(N, M, 11 * self.k).transpose(1, 2))

    def point_channels(self) -> int:
        """Per-point features joined to the encoder's input."""
        return self.channels

    def pooled_channels(self) -> int:
        """Features joined to a scan's vector after feature selection (max and mean)."""
        return 2 * self.channels

    def features(self, points: torch.Tensor, reference: torch.Tensor, window: int
                 ) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """The per-point features ``[(N, c, M)]`` to join to the encoder's input, and the pooled
        ``[(N, c), (N, c)]`` to join to the scan's vector.

        Pooled past the encoder's norms: what the residuals of all its points share is the
        motion (max for the extremes, mean for a sum over the points, as a least-squares fit of
        the residuals is).
        """
        edges = self(points, reference, window)
        return [edges], [edges.max(dim=-1).values, edges.mean(dim=-1)]


class NoCrossScan(nn.Module):
    """The paper: a scan's points meet no other scan's before its vector is selected."""

    def point_channels(self) -> int:
        return 0

    def pooled_channels(self) -> int:
        return 0

    def features(self, points: torch.Tensor, reference: torch.Tensor, window: int) -> tuple[list, list]:
        return [], []


