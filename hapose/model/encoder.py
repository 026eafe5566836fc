"""Per-scan encoder: normals lifted by two 1x1 convolutions, joined with xyz, then DGCNN."""

from __future__ import annotations

import torch
from torch import nn

from hapose.model.config import ModelConfig


class PointNorm(nn.Module):
    """LayerNorm over the channels of each point (and edge) alone: ``(N, C, ...)`` in and out."""

    def __init__(self, channels: int):
        super().__init__()
        self.norm = nn.LayerNorm(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x.movedim(1, -1)).movedim(-1, 1)


def _norm(channels: int, kind: str = "group") -> nn.Module:
    # Not DGCNN's BatchNorm: batches here are a few windows of correlated scans, and a norm that
    # does not depend on the batch behaves the same in training and at inference. GroupNorm
    # normalises each channel group over all the points of a scan, the point norm each point's
    # channels alone.
    if kind == "point":
        return PointNorm(channels)
    if kind == "none":
        return nn.Identity()
    return nn.GroupNorm(min(8, channels), channels)


def knn(x: torch.Tensor, k: int) -> torch.Tensor:
    """Indices of the ``k`` nearest neighbours of every point in feature space.

    Args:
        x: ``(N, C, M)`` features of N point sets.

    Returns:
        ``(N, M, k)`` int64 indices into the M points (each point's own index comes first).
    """
    sq = (x * x).sum(dim=1)  # (N, M)
    dist = sq.unsqueeze(2) - 2 * torch.einsum("ncm,ncl->nml", x, x) + sq.unsqueeze(1)
    return dist.topk(k, dim=-1, largest=False).indices


def edge_features(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """EdgeConv inputs ``[x_j - x_i, x_i]`` for each point i and neighbour j.

    Args:
        x: ``(N, C, M)``; idx: ``(N, M, k)``.

    Returns:
        ``(N, 2C, M, k)``.
    """
    N, C, M = x.shape
    k = idx.shape[-1]
    flat = idx.reshape(N, 1, M * k).expand(N, C, M * k)
    neighbours = torch.gather(x, 2, flat).reshape(N, C, M, k)
    centre = x.unsqueeze(-1).expand(N, C, M, k)
    return torch.cat([neighbours - centre, centre], dim=1)


class EdgeConv(nn.Module):
    """One DGCNN layer: kNN graph on the current features, shared MLP on the edge features
    ``[x_j - x_i, x_i]``, max over the k neighbours.

    The first linear map is applied per point and then gathered, using
    ``W [x_j - x_i; x_i] = W_a x_j + W_b x_i`` with ``W_b`` free: the same function class as
    DGCNN's 1x1 Conv2d on the edge tensor, with k times fewer multiplications.
    """

    def __init__(self, c_in: int, c_out: int, k: int, norm: str = "group"):
        super().__init__()
        self.k = k
        self.neighbour = nn.Conv1d(c_in, c_out, 1, bias=False)
        self.centre = nn.Conv1d(c_in, c_out, 1, bias=False)
        self.post = nn.Sequential(_norm(c_out, norm), nn.LeakyReLU(0.2))

    def forward(self, x: torch.Tensor, graph: torch.Tensor | None = None) -> torch.Tensor:
        """``x``: ``(N, C, M)``; ``graph``: ``(N, G, M)`` features to build the kNN graph on
        (default ``x`` itself)."""
        idx = knn(x if graph is None else graph, self.k)
        N, _, M = x.shape
        a = self.neighbour(x)  # (N, c_out, M)
        c_out = a.shape[1]
        flat = idx.reshape(N, 1, M * self.k).expand(N, c_out, M * self.k)
        edges = torch.gather(a, 2, flat).reshape(N, c_out, M, self.k) + self.centre(x).unsqueeze(-1)
        return self.post(edges).max(dim=-1).values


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

    def __init__(self, c_out: int, k: int, scale: float):
        super().__init__()
        self.k = k
        self.scale = scale
        self.mlp = nn.Sequential(
            nn.Conv1d(11 * k, c_out, 1), nn.LeakyReLU(0.2), nn.Conv1d(c_out, c_out, 1), nn.LeakyReLU(0.2),
        )

    def forward(self, xyz: torch.Tensor, normals: torch.Tensor, ref: torch.Tensor, ref_xyz: torch.Tensor | None = None,
                ref_normals: torch.Tensor | None = None) -> torch.Tensor:
        """``xyz``, ``normals``: ``(N, M, 3)``; ``ref``: ``(N,)``; ``ref_xyz``, ``ref_normals``:
        ``(N, R, 3)`` as for :func:`cross_edges` -> ``(N, c_out, M)``."""
        N, M, _ = xyz.shape
        edges = cross_edges(xyz, normals, ref, self.k, self.scale, ref_xyz, ref_normals)
        return self.mlp(edges.reshape(N, M, 11 * self.k).transpose(1, 2))


class ScanEncoder(nn.Module):
    """Per-point embeddings of each scan.

    Input ``(N, M, C)`` points (x y z in metres, unit normals, optional reflectance) of N scans,
    optionally ``extra_channels`` more features per point (the cross-scan edges); output
    ``(N, M, embed_dim)``.
    """

    def __init__(self, cfg: ModelConfig, extra_channels: int = 0):
        super().__init__()
        self.cfg = cfg
        c_feat = cfg.in_channels - 3
        l1, l2 = cfg.normal_lift
        self.lift = nn.Sequential(
            nn.Conv1d(c_feat, l1, 1, bias=False), _norm(l1, cfg.encoder_norm), nn.LeakyReLU(0.2),
            nn.Conv1d(l1, l2, 1, bias=False), _norm(l2, cfg.encoder_norm), nn.LeakyReLU(0.2),
        )
        c = 3 + l2 + extra_channels
        layers = []
        for c_out in cfg.dgcnn_channels:
            layers.append(EdgeConv(c, c_out, cfg.dgcnn_k, cfg.encoder_norm))
            c = c_out
        self.edges = nn.ModuleList(layers)
        self.fuse = nn.Sequential(
            nn.Conv1d(sum(cfg.dgcnn_channels), cfg.embed_dim, 1, bias=False), _norm(cfg.embed_dim, cfg.encoder_norm),
            nn.LeakyReLU(0.2),
        )

    def forward(self, points: torch.Tensor, extra: torch.Tensor | None = None) -> torch.Tensor:
        """``points``: ``(N, M, C)``; ``extra``: ``(N, extra_channels, M)`` or None."""
        pts = points.transpose(1, 2)  # (N, C, M)
        xyz = pts[:, :3] / self.cfg.xyz_scale
        parts = [xyz, self.lift(pts[:, 3 : self.cfg.in_channels])]
        if extra is not None:
            parts.append(extra)
        x = torch.cat(parts, dim=1)
        outs = []
        graph = xyz if self.cfg.first_graph == "xyz" else None
        for layer in self.edges:
            x = layer(x, graph)
            graph = None
            outs.append(x)
        return self.fuse(torch.cat(outs, dim=1)).transpose(1, 2)
