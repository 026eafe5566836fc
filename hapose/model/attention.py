"""The two attention stages and the feature selection between them."""

from __future__ import annotations

import torch
from torch import nn


def transformer(dim: int, heads: int, ff: int, layers: int, dropout: float) -> nn.Module:
    """A pre-norm transformer encoder of ``layers`` layers (batch first); the identity for 0."""
    if not layers:
        return nn.Identity()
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


class TopS(nn.Module):
    """The paper's feature selection: :func:`top_s_select`, ``(N, M, D)`` -> ``(N, s * D)``."""

    def __init__(self, s: int):
        super().__init__()
        self.s = s

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return top_s_select(features, self.s)


class MeanPool(nn.Module):
    """The mean of each channel over the points, ``(N, M, D)`` -> ``(N, D)``."""

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return features.mean(dim=1)


class OthersOnly(nn.Module):
    """Stage 2's mask for ``masked`` attention: a scan attends to the other scans only (the
    paper's A_kl is defined for k != l). ``True`` = may not attend."""

    def forward(self, window: int, device: torch.device) -> torch.Tensor:
        return torch.eye(window, dtype=torch.bool, device=device)


class AllScans(nn.Module):
    """Stage 2 without a mask (``full``): a scan attends to itself too."""

    def forward(self, window: int, device: torch.device) -> None:
        return None
