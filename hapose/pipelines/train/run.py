"""``hapose train``: a thin trainer over the zarr store.

AdamW, cosine schedule with linear warm-up, gradient clipping, mixed precision on CUDA, a seed for
determinism. ``RUN_DIR`` holds ``config.yaml`` (the resolved config), ``metrics.jsonl`` (one JSON
line per log or validation event) and ``checkpoints/`` (``step_XXXXXXX.pt`` every N steps and
``last.pt``). ``resume=True`` continues from ``last.pt`` exactly: the data of step s depend only on
(seed, s), and the optimizer, scheduler and RNG states are restored.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, ValidationError

import hapose
from hapose.config import StrictModel, dump_yaml, first_difference, load_yaml_mapping, resolve_preset, validation_error
from hapose.errors import ConfigError, HaposeError, StoreError
from hapose.eval.metrics import rotation_angle, window_ape
from hapose.model.config import ModelConfig
from hapose.model.loss import LossConfig

logger = logging.getLogger(__name__)


class AugmentConfig(StrictModel):
    """Frame skipping (a higher apparent speed; stride 0 a stopped car), windows played backwards,
    one rotation about z per window, synthetic speed and synthetic turns."""

    strides: tuple[Annotated[int, Field(ge=0)], ...] = Field((1, 2, 3), min_length=1)
    rotate_z: bool = True
    reverse: float = Field(0.0, ge=0, le=1, description="share of windows played backwards")
    speed: float = Field(0.0, ge=0, le=5, description="max synthetic forward speed added (m per scan); 0 = off")
    speed_fraction: float = Field(1.0, ge=0, le=1, description="share of windows given a synthetic speed")
    yaw_rate: float = Field(0.0, ge=0, le=0.5, description="max synthetic turn rate (rad per scan); 0 = off")
    yaw_fraction: float = Field(0.5, ge=0, le=1, description="share of windows given a synthetic turn")


class TrainConfig(StrictModel):
    """Optimisation, data and bookkeeping of a training run."""

    steps: int = Field(100_000, ge=1)
    batch_size: int = Field(8, ge=1)
    lr: float = Field(3e-4, gt=0)
    weight_decay: float = Field(1e-4, ge=0)
    warmup_steps: int = Field(1_000, ge=0)
    min_lr_ratio: float = Field(0.05, ge=0, le=1)
    grad_clip: float = Field(1.0, gt=0)
    ema_decay: float = Field(
        0.0, ge=0, lt=1,
        description="exponential moving average of the weights (with a warm-up, see ema_decay_at), used for "
        "validation and prediction; 0 = off",
    )
    amp: bool = True
    seed: int = 0
    num_workers: int = Field(4, ge=0)
    log_every: int = Field(20, ge=1)
    val_every: int = Field(1_000, ge=1)
    checkpoint_every: int = Field(1_000, ge=1)
    val_sequences: tuple[str, ...] = ()
    train_sequences: tuple[str, ...] | None = None
    val_windows: int = Field(100, ge=1, description="windows per validation sequence")
    augment: AugmentConfig = AugmentConfig()
    loss: LossConfig = LossConfig()
    device: Literal["auto", "cpu", "cuda"] = "auto"


class RunConfig(StrictModel):
    """Everything a run is made of; ``RUN_DIR/config.yaml`` holds it resolved."""

    model: ModelConfig = ModelConfig()
    train: TrainConfig = TrainConfig()


def _deep_merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def load_run_config(preset: str = "cpu", config_file: str | Path | None = None, overrides: dict | None = None) -> RunConfig:
    """The preset's ``model`` and ``train`` sections, then a YAML file's, then explicit overrides.

    Raises:
        ConfigError: a preset without those sections, an unknown key or a bad value.
    """
    path = resolve_preset(preset)
    data = load_yaml_mapping(path)
    if "model" not in data or "train" not in data:
        raise ConfigError(f"{path} has no model and train sections; training presets: cpu, paper")
    merged = {"model": data["model"], "train": data["train"]}
    sources = [str(path)]
    if config_file is not None:
        cpath = resolve_preset(config_file)
        extra = load_yaml_mapping(cpath)
        extra = {k: v for k, v in extra.items() if k in ("model", "train")} if ("model" in extra or "train" in extra) else extra
        merged = _deep_merge(merged, extra)
        sources.append(str(cpath))
    if overrides:
        merged = _deep_merge(merged, overrides)
    try:
        return RunConfig.model_validate(merged)
    except ValidationError as exc:
        raise validation_error(" + ".join(sources), exc) from None


@dataclass
class TrainReport:
    run_dir: Path
    steps: int
    final_loss: float
    seconds: float
    windows_per_second: float
    last_validation: dict = field(default_factory=dict)


def resolve_device(name: str) -> str:
    import torch

    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise HaposeError("--device cuda asked but torch sees no CUDA device; use --device cpu")
    return name


def lr_factor(step: int, cfg: TrainConfig) -> float:
    """Linear warm-up to 1, then cosine decay to ``min_lr_ratio`` at ``steps``."""
    if cfg.warmup_steps and step < cfg.warmup_steps:
        return (step + 1) / cfg.warmup_steps
    span = max(1, cfg.steps - cfg.warmup_steps)
    progress = min(1.0, (step - cfg.warmup_steps) / span)
    return cfg.min_lr_ratio + (1 - cfg.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * progress))


def ema_decay_at(updates: int, decay: float) -> float:
    """The decay of the weight average after ``updates`` earlier updates: ``(1 + n) / (3 + n)``
    up to ``decay``.

    The average then spans about the last half of the steps so far, until that reaches the
    horizon ``1 / (1 - decay)``: a short run averages its own later steps, not its initial
    weights (a fixed 0.998 from step 1 still holds 13 % of the first step's weights at step
    1,000), and a long one averages as long as asked.
    """
    return min(decay, (1.0 + updates) / (3.0 + updates))


def ema_update(avg: list, new: list, updates, decay: float) -> None:
    """One update of the average, in place: ``d * avg + (1 - d) * new`` with
    ``d = ema_decay_at(updates)``, for all parameters at once (one read of the counter per step,
    not one per parameter, which on CUDA would be a device sync each)."""
    d = ema_decay_at(int(updates), decay)
    for a, n in zip(avg, new):
        a.lerp_(n, 1.0 - d)


def mean_motion(poses_by_seq: list[np.ndarray]) -> np.ndarray:
    """The mean per-scan motion of training sequences, ``(4, 4)``.

    Translation: the mean of consecutive relative translations; rotation: the chordal mean of the
    relative rotations (projected back onto SO(3)).
    """
    from hapose.geometry import consecutive_relative, make_se3

    rel = np.concatenate([consecutive_relative(p) for p in poses_by_seq if len(p) > 1])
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


class _Sampler:
    """Indices ``start, start + 1, ...``: item i of the random-window dataset is batch i // B."""

    def __init__(self, start: int, stop: int):
        self.start, self.stop = start, stop

    def __iter__(self):
        return iter(range(self.start, self.stop))

    def __len__(self):
        return self.stop - self.start


def _atomic_save(obj, path: Path) -> None:
    import torch

    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def build_model(cfg: ModelConfig):
    from hapose.model.network import HAPoseNet

    return HAPoseNet(cfg)


def load_checkpoint(path: str | Path, device: str = "cpu"):
    """Read a checkpoint file; ``HaposeError`` when it is not one of hapose's."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise HaposeError(f"{path} does not exist; expected a checkpoint written by 'hapose train'")
    try:
        ckpt = torch.load(path, map_location=device, weights_only=False)
    except Exception as exc:
        raise HaposeError(f"{path} is not a readable torch checkpoint ({exc.__class__.__name__})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != "hapose-checkpoint":
        raise HaposeError(f"{path} is not a hapose checkpoint")
    return ckpt


def _val_specs(store, sequences, window, count):
    """Evenly spread validation windows (the evaluation protocol's), minus those holding a scan
    that is missing from the store."""
    from hapose.eval.protocol import evenly_spaced_windows
    from hapose.pipelines.windows import WindowSpec

    specs = []
    for name in sequences:
        ok = store.sequence(name).array("scan_ok").astype(bool)
        for s in evenly_spaced_windows(len(ok), window, count):
            if ok[s : s + window].all():
                specs.append(WindowSpec(name, s, 1, window))
    return specs


def run_train(
    store_location: str | Path,
    run_dir: str | Path,
    config: RunConfig,
    *,
    resume: bool = False,
    progress: bool = True,
) -> TrainReport:
    """Train the network on a store; see the module docstring for what ``run_dir`` receives.

    Raises:
        HaposeError: an empty store, sequences too short for a window, unknown validation
            sequences, a run folder already in use, or a checkpoint from another config or store.
    """
    import torch
    from torch.utils.data import DataLoader
    from tqdm.auto import tqdm

    from hapose.model.loss import pose_loss
    from hapose.pipelines.windows import WindowDataset
    from hapose.store import PoseStore

    mcfg, tcfg = config.model, config.train
    store = PoseStore(store_location)
    complete = store.complete_sequences
    if not complete:
        raise StoreError(f"{store_location} holds no complete sequence; run 'hapose preprocess' first")
    unknown = [s for s in tcfg.val_sequences if s not in complete]
    if unknown:
        raise StoreError(
            f"validation sequence {unknown[0]} is not in {store_location}; it holds: {', '.join(complete)}"
        )
    train_seqs = list(tcfg.train_sequences) if tcfg.train_sequences is not None else [s for s in complete if s not in tcfg.val_sequences]
    missing = [s for s in train_seqs if s not in complete]
    if missing:
        raise StoreError(f"training sequence {missing[0]} is not in {store_location}; it holds: {', '.join(complete)}")
    if not train_seqs:
        raise StoreError(f"every sequence of {store_location} is held out for validation; nothing is left to train on")
    ds = WindowDataset.for_model(
        str(store_location), train_seqs, mcfg,
        length=tcfg.steps * tcfg.batch_size, seed=tcfg.seed, strides=tcfg.augment.strides, rotate_z=tcfg.augment.rotate_z,
        reverse=tcfg.augment.reverse, speed=tcfg.augment.speed, speed_fraction=tcfg.augment.speed_fraction,
        yaw_rate=tcfg.augment.yaw_rate, yaw_fraction=tcfg.augment.yaw_fraction,
    )
    if not ds.strides:
        longest = max(train_seqs, key=lambda s: store.sequence(s).num_scans)
        raise StoreError(
            f"no training sequence of {store_location} has {mcfg.window} consecutive valid scans for a window of "
            f"{mcfg.window} (longest: {longest} with {store.sequence(longest).num_scans} scans)"
        )
    val_specs = _val_specs(store, tcfg.val_sequences, mcfg.window, tcfg.val_windows)
    if tcfg.val_sequences and not val_specs:
        raise StoreError(f"validation sequences {', '.join(tcfg.val_sequences)} are shorter than a window of {mcfg.window}")

    run_dir = Path(run_dir)
    ckpt_dir = run_dir / "checkpoints"
    last = ckpt_dir / "last.pt"
    resolved = config.model_dump(mode="json")
    if resume:
        if not last.is_file():
            raise HaposeError(f"{run_dir} has no checkpoints/last.pt to resume from; start it without --resume")
    elif last.is_file():
        raise HaposeError(f"{run_dir} already holds a run; pass --resume to continue it or choose a new RUN_DIR")
    ckpt_dir.mkdir(parents=True, exist_ok=True)

    device = resolve_device(tcfg.device)
    torch.manual_seed(tcfg.seed)
    model = build_model(mcfg).to(device)
    decay, no_decay = [], []
    for name, p in model.named_parameters():
        (no_decay if p.ndim < 2 or "norm" in name or "scan_position" in name else decay).append(p)
    opt = torch.optim.AdamW(
        [{"params": decay, "weight_decay": tcfg.weight_decay}, {"params": no_decay, "weight_decay": 0.0}], lr=tcfg.lr
    )
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: lr_factor(s, tcfg))
    use_amp = tcfg.amp and device == "cuda"
    amp_dtype = torch.bfloat16 if use_amp and torch.cuda.is_bf16_supported() else torch.float16
    scaler = torch.amp.GradScaler("cuda", enabled=use_amp and amp_dtype == torch.float16)
    # Small CPU batches make the weights jitter from step to step (the predicted scale of a window
    # moved by a factor of 2 between checkpoints): validation and prediction use an average.
    ema = None
    if tcfg.ema_decay:
        from torch.optim.swa_utils import AveragedModel

        ema = AveragedModel(model, multi_avg_fn=lambda avg, new, n: ema_update(avg, new, n, tcfg.ema_decay))

    step = 0
    if resume:
        ckpt = load_checkpoint(last, device)
        saved = ckpt["config"]
        try:  # options added since the checkpoint was written take their defaults
            saved = RunConfig.model_validate(saved).model_dump(mode="json")
        except ValidationError:
            pass
        if saved != resolved:
            diff = first_difference(saved, resolved, "the checkpoint")
            raise HaposeError(
                f"{last} was trained with another config ({diff}); "
                "resume with the run's own config.yaml or start a new RUN_DIR"
            )
        if ckpt["store_fingerprint"] != store.fingerprint:
            raise HaposeError(f"{last} was trained on another store (fingerprint differs from {store_location}); resume on the same store")
        model.load_state_dict(ckpt["model"])
        if ema is not None:
            ema.load_state_dict(ckpt["ema"])
        opt.load_state_dict(ckpt["optimizer"])
        sched.load_state_dict(ckpt["scheduler"])
        scaler.load_state_dict(ckpt["scaler"])
        torch.set_rng_state(ckpt["rng"]["torch"])
        step = int(ckpt["step"])
    (run_dir / "config.yaml").write_text(dump_yaml(config))

    val_ds = None
    guesses = {}
    if val_specs:
        val_ds = WindowDataset.for_model(str(store_location), list(tcfg.val_sequences), mcfg, seed=tcfg.seed + 1, specs=val_specs)
        guesses = blind_guesses(mean_motion([store.sequence(s).poses for s in train_seqs]), mcfg.window)

    metrics_path = run_dir / "metrics.jsonl"
    metrics = metrics_path.open("a")

    def log(event: dict) -> None:
        metrics.write(json.dumps(event) + "\n")
        metrics.flush()

    def checkpoint(at: int) -> None:
        state = {
            "format": "hapose-checkpoint",
            "hapose_version": hapose.__version__,
            "config": resolved,
            "store_fingerprint": store.fingerprint,
            "step": at,
            "model": model.state_dict(),
            "ema": ema.state_dict() if ema is not None else None,
            "optimizer": opt.state_dict(),
            "scheduler": sched.state_dict(),
            "scaler": scaler.state_dict(),
            "rng": {"torch": torch.get_rng_state()},
        }
        _atomic_save(state, ckpt_dir / f"step_{at:07d}.pt")
        _atomic_save(state, last)

    def validate(at: int) -> dict:
        res = evaluate_windows(ema.module if ema is not None else model, val_ds, device, batch_size=tcfg.batch_size, guesses=guesses)
        event = {"event": "val", "step": at, **res}
        log(event)
        return event

    loader = DataLoader(
        ds, batch_size=tcfg.batch_size, sampler=_Sampler(step * tcfg.batch_size, tcfg.steps * tcfg.batch_size),
        num_workers=tcfg.num_workers, persistent_workers=False, collate_fn=_collate,
        prefetch_factor=4 if tcfg.num_workers else None,
    )
    t_start = time.perf_counter()
    t_log, windows_since = t_start, 0
    loss_value = float("nan")
    last_val: dict = {}
    start_step = step
    bar = tqdm(total=tcfg.steps, initial=step, unit="step", desc="train", disable=not progress)
    model.train()
    try:
        for batch in loader:
            points = batch["points"].to(device, non_blocking=True)
            gt = batch["poses"].to(device, non_blocking=True)
            with torch.autocast(device_type=device, dtype=amp_dtype, enabled=use_amp):
                pred = model(points)
            loss, parts = pose_loss(pred, gt, tcfg.loss)
            opt.zero_grad(set_to_none=True)
            scaler.scale(loss).backward()
            scaler.unscale_(opt)
            grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), tcfg.grad_clip)
            scaler.step(opt)
            scaler.update()
            sched.step()
            if ema is not None:
                ema.update_parameters(model)
            step += 1
            windows_since += points.shape[0]
            loss_value = float(loss.detach())
            if not math.isfinite(loss_value):
                raise HaposeError(f"training diverged at step {step} (loss {loss_value}); lower train.lr or raise warmup_steps")
            if step % tcfg.log_every == 0 or step == tcfg.steps:
                now = time.perf_counter()
                rate = windows_since / max(now - t_log, 1e-9)
                log({"event": "train", "step": step, "loss": loss_value, "loss_translation": parts["translation"],
                     "loss_rotation": parts["rotation"], "grad_norm": float(grad_norm), "lr": sched.get_last_lr()[0],
                     "windows_per_s": rate, "elapsed_s": now - t_start})
                bar.set_postfix(loss=f"{loss_value:.4f}", win_s=f"{rate:.1f}")
                t_log, windows_since = now, 0
            bar.update(1)
            if val_ds is not None and (step % tcfg.val_every == 0 or step == tcfg.steps):
                last_val = validate(step)
                model.train()
            if step % tcfg.checkpoint_every == 0 or step == tcfg.steps:
                checkpoint(step)
    finally:
        bar.close()
        metrics.close()
    seconds = time.perf_counter() - t_start
    done = step - start_step
    return TrainReport(run_dir, step, loss_value, seconds, done * tcfg.batch_size / seconds if seconds else 0.0, last_val)


def _collate(items: list[dict]) -> dict:
    import torch

    return {
        "points": torch.from_numpy(np.stack([it["points"] for it in items])),
        "poses": torch.from_numpy(np.stack([it["poses"] for it in items])),
        "sequence": [it["sequence"] for it in items],
        "start": [it["start"] for it in items],
        "stride": [it["stride"] for it in items],
    }


#: A validation window "turns" when its last scan is turned by more than this from its first (rad).
TURN_THRESHOLD = 0.05


def is_turning(poses: np.ndarray) -> bool:
    """Whether a window's GT ``(W, 4, 4)`` turns: its last scan rotated by more than
    :data:`TURN_THRESHOLD` from its first."""
    return bool(rotation_angle((np.linalg.inv(poses[0]) @ poses[-1])[:3, :3]) > TURN_THRESHOLD)


def evaluate_windows(model, dataset, device: str, *, batch_size: int = 8, guesses: dict | None = None,
                     on_window=None) -> dict:
    """Mean window APE of the model over a fixed-window dataset, and of input-blind guesses.

    Drives go straight most of the time, so the mean rotation error says little about turns on its
    own: the same figures are also given over the windows that turn (GT rotation between the first
    and the last scan above :data:`TURN_THRESHOLD`) and over the others. ``on_window(pred, gt)``,
    when given, receives each window's predicted and GT poses (float64 ``(W, 4, 4)``).

    Returns:
        ``{"ape_t": m, "ape_r": rad, "windows": n}`` plus ``"<guess>_ape_t"``/``"_ape_r"`` per guess,
        and the same keys again under ``"turning"`` and ``"straight"`` (each with its ``windows``).
    """
    import torch

    model.eval()
    names = ["model", *(guesses or {})]
    errors = {name: [] for name in names}  # (t, r) per window
    turning = []
    with torch.no_grad():
        for start in range(0, len(dataset), batch_size):
            items = [dataset[i] for i in range(start, min(start + batch_size, len(dataset)))]
            batch = _collate(items)
            pred = model(batch["points"].to(device)).float().cpu().numpy().astype(np.float64)
            gt = batch["poses"].numpy().astype(np.float64)
            for p, g in zip(pred, gt):
                turning.append(is_turning(g))
                errors["model"].append(window_ape(p, g))
                if on_window is not None:
                    on_window(p, g)
                for name, guess in (guesses or {}).items():
                    errors[name].append(window_ape(guess[: len(g)], g))
    turning = np.array(turning, dtype=bool)

    def summary(sel: np.ndarray) -> dict:
        out = {"windows": int(sel.sum())}
        for name in names:
            e = np.array(errors[name], dtype=np.float64).reshape(-1, 2)[sel]
            prefix = "" if name == "model" else f"{name}_"
            out[f"{prefix}ape_t"] = float(e[:, 0].mean()) if len(e) else None
            out[f"{prefix}ape_r"] = float(e[:, 1].mean()) if len(e) else None
        return out

    out = summary(np.ones(len(turning), dtype=bool))
    out["turning"] = summary(turning)
    out["straight"] = summary(~turning)
    return out
