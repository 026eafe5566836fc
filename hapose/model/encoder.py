"""Per-scan encoder: normals lifted by two 1x1 convolutions, joined with xyz, then DGCNN."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from hapose.model.config import EncoderConfig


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


def _graph_on_xyz(xyz: torch.Tensor) -> torch.Tensor:
    return xyz


def _graph_on_features(xyz: torch.Tensor) -> None:
    return None


class ScanEncoder(nn.Module):
    """Per-point embeddings of each scan.

    Input ``(N, M, C)`` points (x y z in metres, unit normals, optional reflectance) of N scans,
    and optionally ``extra_channels`` more features per point (the cross-scan edges); output
    ``(N, M, embed_dim)``.

    Args:
        cfg: the encoder's sizes.
        in_channels: C, the channels it reads (6, or 7 with reflectance).
        norm: the normalisation after each convolution (``group``, ``point`` or ``none``).
        first_graph: what the first EdgeConv layer's kNN graph is built on (``features`` or
            ``xyz``); later layers use their input features.
        extra_channels: per-point features joined to the input.
    """

    def __init__(self, cfg: EncoderConfig, in_channels: int, *, norm: str = "group", first_graph: str = "features",
                 extra_channels: int = 0):
        super().__init__()
        self.xyz_scale = cfg.xyz_scale
        self.in_channels = in_channels
        self.first_graph = _graph_on_xyz if first_graph == "xyz" else _graph_on_features
        l1, l2 = cfg.normal_lift
        self.lift = nn.Sequential(
            nn.Conv1d(in_channels - 3, l1, 1, bias=False), _norm(l1, norm), nn.LeakyReLU(0.2),
            nn.Conv1d(l1, l2, 1, bias=False), _norm(l2, norm), nn.LeakyReLU(0.2),
        )
        c = 3 + l2 + extra_channels
        layers = []
        for c_out in cfg.channels:
            layers.append(EdgeConv(c, c_out, cfg.k, norm))
            c = c_out
        self.edges = nn.ModuleList(layers)
        self.fuse = nn.Sequential(
            nn.Conv1d(sum(cfg.channels), cfg.embed_dim, 1, bias=False), _norm(cfg.embed_dim, norm), nn.LeakyReLU(0.2),
        )

    def forward(self, points: torch.Tensor, extra: Sequence[torch.Tensor] = ()) -> torch.Tensor:
        """``points``: ``(N, M, C)``; ``extra``: tensors ``(N, c, M)`` joined to the input."""
        pts = points.transpose(1, 2)  # (N, C, M)
        xyz = pts[:, :3] / self.xyz_scale
        x = torch.cat([xyz, self.lift(pts[:, 3 : self.in_channels]), *extra], dim=1)
        outs = []
        graph = self.first_graph(xyz)
        for layer in self.edges:
            x = layer(x, graph)
            graph = None
            outs.append(x)
        return self.fuse(torch.cat(outs, dim=1)).transpose(1, 2)
