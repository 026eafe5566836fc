"""The pose decoder: from a pair of scan vectors to a rigid pose, and how pairs are formed
along the window (against the first scan, or the previous one)."""

from __future__ import annotations

import torch
from torch import nn

from hapose.model.config import DecoderConfig, DifferenceConfig


def _gram_schmidt(x: torch.Tensor) -> torch.Tensor:
    import roma

    return roma.special_gramschmidt(x.reshape(*x.shape[:-1], 3, 2))


def _procrustes(x: torch.Tensor) -> torch.Tensor:
    import roma

    return roma.special_procrustes(x.reshape(*x.shape[:-1], 3, 3))


class PoseDecoder(nn.Module):
    """Two-stage MLP from ``inputs`` vectors of width ``dim`` each (a scan's, its reference
    scan's, and any extension's) to a rigid pose in the reference scan's frame.

    Outputs 3 translation features and 6 (Gram-Schmidt) or 9 (Procrustes) rotation features; the
    last layer starts at the identity so an untrained network predicts no motion.
    """

    def __init__(self, cfg: DecoderConfig, dim: int, inputs: int = 2):
        super().__init__()
        # roma imports torch._dynamo (about 2 s): here, with the model, rather than in the first forward
        import roma  # noqa: F401

        h1, h2 = cfg.hidden
        self.translation_scale = cfg.translation_scale
        n_rot = 6 if cfg.rotation == "6d" else 9
        self.to_rotation = _gram_schmidt if cfg.rotation == "6d" else _procrustes
        self.mlp = nn.Sequential(nn.Linear(inputs * dim, h1), nn.LeakyReLU(0.2), nn.Linear(h1, h2), nn.LeakyReLU(0.2))
        self.head = nn.Linear(h2, 3 + n_rot)
        with torch.no_grad():
            self.head.weight.mul_(0.01)
            self.head.bias.zero_()
            eye = torch.eye(3)[:, :2] if n_rot == 6 else torch.eye(3)
            self.head.bias[3:] = eye.reshape(-1)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        """``inputs``: ``(..., D)`` each -> ``(..., 4, 4)`` poses of the scans in the reference frame."""
        out = self.head(self.mlp(torch.cat(inputs, dim=-1))).float()
        T = torch.zeros(*out.shape[:-1], 4, 4, dtype=out.dtype, device=out.device)
        T[..., :3, :3] = self.to_rotation(out[..., 3:])
        T[..., :3, 3] = out[..., :3] * self.translation_scale
        T[..., 3, 3] = 1.0
        return T


class AbsoluteSteps(nn.Module):
    """The paper: scan k is decoded against the window's first scan, straight to ``T_first_k``."""

    def references(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, W, D)`` -> ``(B, W - 1, D)``: the reference vector of scans 1 .. W - 1."""
        return x[:, :1].expand(x.shape[0], x.shape[1] - 1, x.shape[2])

    def compose(self, first: torch.Tensor, decoded: torch.Tensor) -> torch.Tensor:
        """``first``: ``(B, 1, 4, 4)`` identities; ``decoded``: ``(B, W - 1, 4, 4)`` ->
        ``(B, W, 4, 4)`` ``T_first_k``."""
        return torch.cat([first, decoded], dim=1)


class IncrementalSteps(nn.Module):
    """Scan k is decoded against scan k - 1 to the step ``T_{k-1}_k``; the poses are their
    products along the window."""

    def references(self, x: torch.Tensor) -> torch.Tensor:
        return x[:, :-1]

    def compose(self, first: torch.Tensor, decoded: torch.Tensor) -> torch.Tensor:
        # T_first_k = T_first_{k-1} @ T_{k-1}_k
        poses = [first[:, 0]]
        for k in range(decoded.shape[1]):
            poses.append(poses[-1] @ decoded[:, k])
        return torch.stack(poses, dim=1)


class SelectedDifference(nn.Module):
    """The ``decoder_difference`` extension: the change of a scan's selected vector from its
    reference scan's, over the reference's root mean square over the channels (so that the
    speed it carries keeps its magnitude, which a norm of the difference would remove), times
    ``scale``."""

    inputs = 1

    def __init__(self, cfg: DifferenceConfig):
        super().__init__()
        self.scale = cfg.scale

    def forward(self, s: torch.Tensor, s_ref: torch.Tensor) -> list[torch.Tensor]:
        """``s``, ``s_ref``: ``(B, W - 1, D)`` -> ``[(B, W - 1, D)]``."""
        rms = s_ref.pow(2).mean(dim=-1, keepdim=True).sqrt().clamp_min(1e-6)
        return [(s - s_ref) / rms * self.scale]


class NoDifference(nn.Module):
    """The paper: the decoder reads the two scans' vectors alone."""

    inputs = 0

    def forward(self, s: torch.Tensor, s_ref: torch.Tensor) -> list[torch.Tensor]:
        return []
