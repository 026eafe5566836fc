"""Validation: the model's mean window APE on fixed held-out windows, beside input-blind guesses
that it must beat, over all windows and apart over the turning and the straight ones."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hapose.eval.metrics import window_ape
from hapose.eval.protocol import is_turning
from hapose.geometry import consecutive_relative, make_se3


def mean_motion(poses_velo_by_seq: list[np.ndarray]) -> np.ndarray:
    """The mean per-scan motion of training sequences (their ``(F, 4, 4)`` GT), ``(4, 4)``.

    Translation: the mean of consecutive relative translations; rotation: the chordal mean of the
    relative rotations (projected back onto SO(3)).
    """
    rel = np.concatenate([consecutive_relative(p) for p in poses_velo_by_seq if len(p) > 1])
    U, _, Vt = np.linalg.svd(rel[:, :3, :3].mean(axis=0))
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    return make_se3(R, rel[:, :3, 3].mean(axis=0))


def blind_guesses(mean_step: np.ndarray, window: int) -> dict[str, np.ndarray]:
    """Input-blind window predictions: identity, and the mean motion repeated over the window."""
    guesses = {"identity": np.tile(np.eye(4), (window, 1, 1))}
    chain = [np.eye(4)]
    for _ in range(window - 1):
        chain.append(chain[-1] @ mean_step)
    guesses["mean_motion"] = np.stack(chain)
    return guesses


def validation_windows(store, sequences, window: int, count: int) -> list:
    """Evenly spread windows of each sequence (the evaluation protocol's), minus those holding a
    scan that is missing from the store: ``WindowSpec`` list."""
    from hapose.eval.protocol import evenly_spaced_windows
    from hapose.pipelines.train.data import WindowSpec

    specs = []
    for name in sequences:
        ok = store.sequence(name).array("scan_ok").astype(bool)
        for s in evenly_spaced_windows(len(ok), window, count):
            if ok[s : s + window].all():
                specs.append(WindowSpec(name, s, 1, window))
    return specs


@dataclass(frozen=True)
class WindowErrors:
    """Mean window APE of one predictor: translation (m) and rotation (rad); None over no window."""

    ape_t: float | None
    ape_r: float | None


@dataclass(frozen=True)
class ValidationSplit:
    """The model's and each guess's errors over one set of windows."""

    windows: int
    model: WindowErrors
    guesses: dict[str, WindowErrors] = field(default_factory=dict)

    def to_dict(self) -> dict:
        """``{"windows", "ape_t", "ape_r", "<guess>_ape_t", "<guess>_ape_r", ...}``."""
        out = {"windows": self.windows, "ape_t": self.model.ape_t, "ape_r": self.model.ape_r}
        for name, e in self.guesses.items():
            out[f"{name}_ape_t"], out[f"{name}_ape_r"] = e.ape_t, e.ape_r
        return out


@dataclass(frozen=True)
class ValidationResult:
    """One validation: over all windows, the turning ones and the straight ones."""

    all: ValidationSplit
    turning: ValidationSplit
    straight: ValidationSplit

    def to_dict(self) -> dict:
        """The flat record of ``metrics.jsonl``: :meth:`ValidationSplit.to_dict` of all windows
        plus ``"turning"`` and ``"straight"``."""
        return {**self.all.to_dict(), "turning": self.turning.to_dict(), "straight": self.straight.to_dict()}


def validate_windows(model, dataset, device: str, *, batch_size: int = 8, guesses: dict | None = None,
                     on_window=None) -> ValidationResult:
    """Mean window APE of the model over a fixed-window dataset, and of input-blind guesses.

    Drives go straight most of the time, so the mean rotation error says little about turns on its
    own: the same figures are also given over the windows that turn (GT rotation between the first
    and the last scan above :data:`~hapose.eval.protocol.TURN_THRESHOLD`) and over the others. ``on_window(pred, gt)``,
    when given, receives each window's predicted and GT poses (float64 ``(W, 4, 4)``).
    """
    import torch

    from hapose.pipelines.train.data import WorkerFailure, collate

    model.eval()
    guesses = guesses or {}
    errors: dict[str, list[tuple[float, float]]] = {name: [] for name in ["model", *guesses]}  # (t, r) per window
    turning_windows: list[bool] = []
    with torch.no_grad():
        for start in range(0, len(dataset), batch_size):
            batch = collate([dataset[i] for i in range(start, min(start + batch_size, len(dataset)))])
            if isinstance(batch, WorkerFailure):  # only a DataLoader worker's item is one; here the dataset raises
                raise batch.error
            pred = model(**batch["scans"].inputs(device)).float().cpu().numpy().astype(np.float64)
            gt = batch["poses"].numpy().astype(np.float64)
            for p, g in zip(pred, gt):
                turning_windows.append(is_turning(g))
                errors["model"].append(window_ape(p, g))
                if on_window is not None:
                    on_window(p, g)
                for name, guess in guesses.items():
                    errors[name].append(window_ape(guess[: len(g)], g))
    turning = np.array(turning_windows, dtype=bool)

    def mean(name: str, sel: np.ndarray) -> WindowErrors:
        e = np.array(errors[name], dtype=np.float64).reshape(-1, 2)[sel]
        return WindowErrors(float(e[:, 0].mean()), float(e[:, 1].mean())) if len(e) else WindowErrors(None, None)

    def split(sel: np.ndarray) -> ValidationSplit:
        return ValidationSplit(int(sel.sum()), mean("model", sel), {name: mean(name, sel) for name in guesses})

    return ValidationResult(split(np.ones(len(turning), dtype=bool)), split(turning), split(~turning))
