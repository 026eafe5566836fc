"""PNG plots of evaluations, drawn headless (matplotlib's Agg backend).

- ``XX_top.png``: top view (x-z plane of the KITTI camera frame: x right, z forward) of the GT,
  the estimate anchored at the GT's first pose and, with the sequence protocol, the estimate after
  the SE(3) Umeyama alignment.
- ``XX_errors.png``: per-scan translation (m) and rotation (deg) APE against the scan index, and
  the window protocol's per-window APE RMSE at each window's first scan.
- the comparison table of several methods (``hapose report``) and the alignment figure of one
  window's scans under several trajectories (``hapose render``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hapose.errors import HaposeError
from hapose.eval.evaluation import SequenceEvaluation


def pyplot():
    """matplotlib.pyplot on the headless Agg backend; a HaposeError naming the fix when it is missing."""
    try:
        import matplotlib
    except ImportError:
        raise HaposeError(
            "--plots needs matplotlib, which is not installed; install it with `pip install matplotlib`"
        ) from None
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def plot_sequence(result: SequenceEvaluation, out_dir: str | Path, dpi: int = 120) -> list[Path]:
    """Write ``{name}_top.png`` and ``{name}_errors.png`` into ``out_dir`` (created if needed).

    Args:
        result: a sequence's evaluation, with its ``per_scan`` arrays.
        out_dir: folder for the PNGs.
        dpi: resolution.

    Returns:
        The two paths written.
    """
    plt = pyplot()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ps = result.per_scan
    name = result.name

    fig, ax = plt.subplots(figsize=(7, 7))
    gt = ps["gt_xyz"]
    ax.plot(gt[:, 0], gt[:, 2], color="black", lw=1.5, label="ground truth")
    ax.plot(
        ps["est_anchored_xyz"][:, 0],
        ps["est_anchored_xyz"][:, 2],
        color="tab:red",
        lw=1.0,
        label="estimate (anchored at first scan)",
    )
    if "est_aligned_xyz" in ps:
        ax.plot(
            ps["est_aligned_xyz"][:, 0],
            ps["est_aligned_xyz"][:, 2],
            color="tab:blue",
            lw=1.0,
            ls="--",
            label="estimate (SE(3) Umeyama aligned)",
        )
    ax.plot(gt[0, 0], gt[0, 2], "ko", ms=5, label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m, right)")
    ax.set_ylabel("z (m, forward)")
    ax.set_title(f"sequence {name}: top view, camera-0 frame ({result.num_scans} scans, {result.length_m:.0f} m)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    top = out_dir / f"{name}_top.png"
    fig.tight_layout()
    fig.savefig(top, dpi=dpi)
    plt.close(fig)

    fig, (ax_t, ax_r) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    idx = np.arange(result.num_scans)
    ax_t.plot(idx, ps["ape_t_m"], color="tab:red", lw=1.0, label="APE anchored")
    ax_r.plot(idx, np.degrees(ps["ape_r_rad"]), color="tab:red", lw=1.0, label="APE anchored")
    if "ape_aligned_t_m" in ps:
        ax_t.plot(idx, ps["ape_aligned_t_m"], color="tab:blue", lw=1.0, label="APE Umeyama aligned")
        ax_r.plot(idx, np.degrees(ps["ape_aligned_r_rad"]), color="tab:blue", lw=1.0, label="APE Umeyama aligned")
    w = result.windows
    if w is not None and w.count:
        ax_t.plot(w.starts, w.translation_m, "g.", ms=4, label=f"window APE RMSE (W={w.window})")
        ax_r.plot(w.starts, np.degrees(w.rotation_rad), "g.", ms=4, label=f"window APE RMSE (W={w.window})")
    ax_t.set_ylabel("translation error (m)")
    ax_r.set_ylabel("rotation error (deg)")
    ax_r.set_xlabel("scan index")
    ax_t.set_title(f"sequence {name}: per-scan errors")
    for a in (ax_t, ax_r):
        a.grid(True, alpha=0.3)
        a.legend(loc="upper left", fontsize=8)
    errors = out_dir / f"{name}_errors.png"
    fig.tight_layout()
    fig.savefig(errors, dpi=dpi)
    plt.close(fig)
    return [top, errors]


#: The columns of a quality table that :func:`plot_quality` draws.
QUALITY_COLUMNS = ("frame", "guess", "fitness", "weakest", "weak", "loop")


def plot_quality(name: str, quality: dict[str, np.ndarray], out_dir: str | Path, *,
                 ape_t_m: np.ndarray | None = None, dpi: int = 120) -> Path:
    """Write ``{name}_quality.png``: a refined trajectory's per-scan quality along the drive
    (``XX.quality.csv``'s columns, docs/prediction.md): fitness and the weakest direction's
    eigenvalue, the scans whose step another guess than the network's carried, the weak scans and
    those in closed loops shaded, and the per-scan APE beside them when given.

    Args:
        name: the sequence.
        quality: the quality table's columns (``frame``, ``guess``, ``fitness``, ``weakest``,
            ``weak``, ``loop``).
        ape_t_m: ``(F,)`` the per-scan translation APE (m), one a row of ``quality``.
    """
    plt = pyplot()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    frame = np.asarray(quality["frame"])
    panels = 3 if ape_t_m is not None else 2
    fig, axes = plt.subplots(panels, 1, figsize=(10, 2.4 * panels + 0.6), sharex=True)

    def shade(ax, mask, color, label):
        runs = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
        for k, (a, b) in enumerate(zip(runs[::2], runs[1::2], strict=True)):
            ax.axvspan(frame[a] - 0.5, frame[b - 1] + 0.5, color=color, alpha=0.25, lw=0,
                       label=label if k == 0 else None)

    weak = np.asarray(quality["weak"]) == 1
    loop = np.asarray(quality["loop"]) == 1
    guess = np.asarray(quality["guess"]).astype(str)
    other = ~np.isin(guess, ["network", "poses", "origin", "none"])
    ax = axes[0]
    ax.plot(frame, quality["fitness"], color="tab:blue", lw=1.0, label="fitness")
    if other.any():
        ax.plot(frame[other], np.asarray(quality["fitness"])[other], "o", color="tab:orange", ms=3,
                label="step from another guess")
    ax.set_ylabel("fitness")
    ax.set_ylim(0, 1.05)
    ax = axes[1]
    ax.plot(frame, quality["weakest"], color="tab:purple", lw=1.0, label="weakest eigenvalue")
    ax.set_ylabel("weakest (0 to 1/3)")
    ax.set_ylim(0, 0.36)
    if ape_t_m is not None:
        axes[2].plot(frame, ape_t_m, color="tab:red", lw=1.0, label="APE anchored")
        axes[2].set_ylabel("translation error (m)")
    for ax in axes:
        shade(ax, weak, "tab:red", f"weakly registered ({int(weak.sum())})")
        shade(ax, loop, "tab:green", f"in a closed loop ({int(loop.sum())})")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("frame")
    axes[0].set_title(f"sequence {name}: registration quality along the drive")
    path = out_dir / f"{name}_quality.png"
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_training(metrics_jsonl: str | Path, out_png: str | Path, dpi: int = 120) -> Path:
    """The learning curve of a run: training loss and validation window APE against the steps,
    with the two input-blind guesses (identity, mean motion) as reference lines.

    Args:
        metrics_jsonl: a run's ``metrics.jsonl`` (``hapose train``).
        out_png: the PNG to write.
    """
    import json

    plt = pyplot()
    events = [json.loads(line) for line in Path(metrics_jsonl).read_text().splitlines() if line.strip()]
    train = [e for e in events if e.get("event") == "train"]
    val = [e for e in events if e.get("event") == "val"]
    turns = [e for e in val if (e.get("turning") or {}).get("windows")]
    fig, axes = plt.subplots(1, 4 if turns else 3, figsize=(20 if turns else 15, 4))
    ax = axes[0]
    ax.semilogy([e["step"] for e in train], [e["loss"] for e in train], lw=0.8, label="loss")
    ax.semilogy(
        [e["step"] for e in train],
        [e["loss_translation"] for e in train],
        lw=0.6,
        alpha=0.7,
        label="MSE translation (m²)",
    )
    ax.semilogy(
        [e["step"] for e in train], [e["loss_rotation"] for e in train], lw=0.6, alpha=0.7, label="geodesic (rad)"
    )
    ax.set(xlabel="step", title="training loss")
    ax.legend()
    for ax, key, unit in ((axes[1], "t", "m"), (axes[2], "r", "rad")):
        steps = [e["step"] for e in val]
        ax.plot(steps, [e[f"ape_{key}"] for e in val], "o-", label="model")
        for guess, style in (("identity", "--"), ("mean_motion", ":")):
            if val and f"{guess}_ape_{key}" in val[0]:
                ax.axhline(
                    val[0][f"{guess}_ape_{key}"], ls=style, color="gray", label=f"{guess.replace('_', ' ')} guess"
                )
        ax.set(
            xlabel="step",
            ylabel=f"window APE ({unit})",
            title=f"validation window APE, {'translation' if key == 't' else 'rotation'}",
        )
        ax.set_ylim(bottom=0)
        ax.legend()
    if turns:
        # Drives mostly go straight: the rotation error over the windows that turn, on its own.
        ax = axes[3]
        ax.plot([e["step"] for e in turns], [e["turning"]["ape_r"] for e in turns], "o-", label="model")
        ax.plot(
            [e["step"] for e in turns],
            [e["straight"]["ape_r"] for e in turns],
            "s-",
            ms=3,
            alpha=0.7,
            label="model, straight windows",
        )
        ax.axhline(turns[0]["turning"]["identity_ape_r"], ls="--", color="gray", label="identity guess")
        ax.set(
            xlabel="step",
            ylabel="window APE (rad)",
            title=f"rotation over the {turns[0]['turning']['windows']} turning windows",
        )
        ax.set_ylim(bottom=0)
        ax.legend()
    fig.tight_layout()
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=dpi)
    plt.close(fig)
    return out_png


def plot_comparison(cmp, out_png: str | Path, dpi: int = 120) -> Path:
    """The comparison table of :func:`hapose.eval.comparison.build_comparison` as a PNG: a row
    per method, the best value of each column in bold on a green cell.

    Args:
        cmp: a :class:`~hapose.eval.comparison.Comparison`.
        out_png: the PNG to write (its folder is created).
    """
    plt = pyplot()
    header = ["method"] + [c.label.replace(" ", "\n", 1) for c in cmp.columns]
    cells = [[name] + [cmp.cell(c, i) for c in cmp.columns] for i, name in enumerate(cmp.names)]
    width = 1.8 + 0.95 * len(cmp.columns) + 0.06 * max(len(n) for n in cmp.names)
    fig, ax = plt.subplots(figsize=(width, 0.9 + 0.38 * (len(cells) + 2)))
    ax.axis("off")
    table = ax.table(cellText=cells, colLabels=header, loc="center", cellLoc="right", colLoc="center")
    table.auto_set_font_size(False)
    table.set_fontsize(9)
    table.scale(1.0, 1.5)
    for (r, c), cell in table.get_celld().items():
        if r == 0:
            cell.set_text_props(weight="bold")
            cell.set_facecolor("#e8e8e8")
            cell.set_height(cell.get_height() * 1.7)  # two-line labels
        elif c == 0:
            cell.set_text_props(ha="left")
        elif (r - 1) in cmp.columns[c - 1].best:
            cell.set_text_props(weight="bold")
            cell.set_facecolor("#d5f0d5")
    table.auto_set_column_width(list(range(len(header))))
    ax.set_title(f"window APE (W={cmp.window}) and time per window; best per column bold", fontsize=10)
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=dpi, bbox_inches="tight", pad_inches=0.15)
    plt.close(fig)
    return out_png


def plot_alignment(
    clouds: list[np.ndarray],
    panels: list[tuple[str, np.ndarray | None]],
    out_png: str | Path,
    *,
    frame_ids: list[int] | None = None,
    title: str = "",
    panel_px: int = 600,
    dpi: int = 100,
    point_size: float = 0.4,
) -> Path:
    """The seed paper's alignment figure: top views of one window's scans, one panel per set of
    poses, one colour per scan; a good trajectory makes the scans' structures coincide.

    Args:
        clouds: per scan ``(N_k, 3)`` points in its own LiDAR frame.
        panels: ``(title, poses)``; poses ``(W, 4, 4)`` ``T_first_k`` (LiDAR, window's first
            scan), or ``None`` to draw every scan unaligned in its own frame.
        out_png: the PNG (its folder is created).
        frame_ids: the scans' frame numbers for the legend.
        title: the figure's title.
        panel_px, dpi: each panel is ``panel_px`` pixels square: the image is exactly
            ``(len(panels) * panel_px) x panel_px``.

    Returns:
        The path written.
    """
    plt = pyplot()
    n = len(clouds)
    cmap = plt.get_cmap("tab10" if n <= 10 else "turbo")
    colours = [cmap(k if n <= 10 else k / max(n - 1, 1)) for k in range(n)]
    size = panel_px / dpi
    fig, axes = plt.subplots(1, len(panels), figsize=(size * len(panels), size), dpi=dpi, squeeze=False)
    drawn = []
    for title_k, poses in panels:
        pts = []
        for k, c in enumerate(clouds):
            T = np.eye(4) if poses is None else poses[k]
            pts.append(c @ T[:3, :3].T + T[:3, 3])
        drawn.append((title_k, pts, None if poses is None else poses[:, :3, 3]))
    allxy = np.concatenate([p[:, :2] for _, pts, _ in drawn for p in pts])
    lo, hi = np.percentile(allxy, 0.5, axis=0), np.percentile(allxy, 99.5, axis=0)
    centre, half = (lo + hi) / 2, max(hi - lo) / 2 * 1.02
    for ax, (title_k, pts, positions) in zip(axes[0], drawn):
        for k, p in enumerate(pts):
            label = f"frame {frame_ids[k]}" if frame_ids is not None else f"scan {k}"
            ax.scatter(p[:, 0], p[:, 1], s=point_size, color=colours[k], linewidths=0, rasterized=True, label=label)
        if positions is not None:
            ax.scatter(positions[:, 0], positions[:, 1], s=14, c=colours, edgecolors="black", linewidths=0.5, zorder=3)
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_aspect("equal")
        ax.set_title(title_k, fontsize=9)
        ax.tick_params(labelsize=7)
        ax.set_xlabel("x (m, forward)", fontsize=7)
        ax.set_ylabel("y (m, left)", fontsize=7)
    leg = axes[0][0].legend(loc="lower left", fontsize=6, markerscale=12, ncol=2, framealpha=0.8)
    for h in leg.legend_handles:
        h.set_alpha(1.0)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.96) if title else None)
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=dpi)
    plt.close(fig)
    return out_png
