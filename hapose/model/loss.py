"""The training loss: relative poses of scan pairs, MSE on translation + geodesic on rotation."""

from __future__ import annotations

from typing import Literal

import torch
from pydantic import Field

from hapose.config import StrictModel


class LossConfig(StrictModel):
    """``alpha * MSE(dt*_ij, dt_ij) + beta * geodesic(dR*_ij, dR_ij)``.

    Attributes:
        alpha, beta: weights of translation and rotation terms.
        pairs: ``all`` pairs i < j of the window, or ``consecutive`` (j = i + 1).
        clamping: passed to ``roma.rotmat_geodesic_distance``; below 1 keeps gradients finite
            when two rotations coincide.
    """

    alpha: float = Field(1.0, ge=0)
    beta: float = Field(1.0, ge=0)
    pairs: Literal["all", "consecutive"] = "all"
    clamping: float = Field(1.0 - 1e-6, gt=0, le=1.0)


def pair_indices(window: int, pairs: str = "all") -> tuple[torch.Tensor, torch.Tensor]:
    """Index tensors ``(i, j)`` of the scan pairs with i < j."""
    if pairs == "consecutive":
        i = torch.arange(window - 1)
        return i, i + 1
    i, j = torch.triu_indices(window, window, offset=1)
    return i, j


def relative_poses(T_first_k: torch.Tensor, i: torch.Tensor, j: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Relative motions ``T_i_j = inv(T_first_i) @ T_first_j``: scan j in scan i's frame.

    Args:
        T_first_k: ``(B, W, 4, 4)`` poses in the first scan's frame.

    Returns:
        ``R_ij (B, P, 3, 3)``, ``t_ij (B, P, 3)`` for the P pairs.
    """
    R, t = T_first_k[..., :3, :3], T_first_k[..., :3, 3]
    R_i_T = R[:, i].transpose(-1, -2)
    R_ij = R_i_T @ R[:, j]
    t_ij = (R_i_T @ (t[:, j] - t[:, i]).unsqueeze(-1)).squeeze(-1)
    return R_ij, t_ij


def pose_loss(
    pred: torch.Tensor, gt: torch.Tensor, cfg: LossConfig | None = None
) -> tuple[torch.Tensor, dict[str, float]]:
    """The loss over the pairs of each window.

    Args:
        pred: ``(B, W, 4, 4)`` predicted ``T_first_k``.
        gt: ``(B, W, 4, 4)`` GT in the same convention.
        cfg: weights and pairs.

    Returns:
        The scalar loss and its parts ``{"translation": MSE (m^2, mean over pairs and x y z),
        "rotation": mean geodesic angle (rad)}``.
    """
    import roma

    cfg = cfg or LossConfig()
    i, j = pair_indices(pred.shape[1], cfg.pairs)
    R_p, t_p = relative_poses(pred.float(), i, j)
    R_g, t_g = relative_poses(gt.float(), i, j)
    mse = ((t_p - t_g) ** 2).mean()
    geo = roma.rotmat_geodesic_distance(R_p, R_g, clamping=cfg.clamping).mean()
    loss = cfg.alpha * mse + cfg.beta * geo
    return loss, {"translation": float(mse.detach()), "rotation": float(geo.detach())}
