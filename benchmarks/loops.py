"""Whole drives with and without loop closure: hapose refined with and without loops, kiss-icp, kiss-slam.

Drives, simulated (``hapose simulate``): ``--revisit-drives`` drives of ``--frames`` scans that
come back over their streets (``--revisits``, same and opposite direction), and ``--plain-drives``
that never do (seeds whose GT holds no loop: the simulator's towns repeat similar blocks, a fair
test of false loops). Each drive is preprocessed with the default preset, then the methods run
side by side as whole commands, each timed from its start to its exit:

* ``hapose+loops``: ``hapose predict STORE OUT --refine icp`` (loops on, the default);
* ``hapose``: the same with ``--loops off``;
* ``kiss-icp``: ``hapose baseline kiss-icp ROOT OUT --no-kitti-correction``;
* ``kiss-slam``: kiss-slam 0.0.2 at its defaults, run from its own venv (``--kiss-slam-python``;
  its pins do not fit hapose's: experiments/2026-12-22-slam-libraries) by
  ``benchmarks/kiss_slam_runner.py``; left out when no such interpreter is given.

Metrics (``hapose evaluate``'s, KITTI camera frame): ATE (whole-drive APE RMSE after an SE(3)
Umeyama alignment), t_rel / r_rel (the devkit's), mean window APE (windows of 10); loop closure's
loops against the GT's (:mod:`hapose.eval.loops`: found, true, false, recall of the revisited
places); the map's sharpness (``hapose map --sharpness``, every 10th scan) with and without loops.
A top-down figure of the first revisiting drive (GT, kiss-icp, hapose with and without loops,
the accepted loop edges) goes beside the JSON.

Every step's output is kept under ``--work`` and reused when present, so an interrupted run goes
on where it stopped.

Usage: ``python benchmarks/loops.py --work DIR [--kiss-slam-python /path/to/venv/bin/python]
[--json out.json]``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HAPOSE = [sys.executable, "-m", "hapose"]


def _timed(cmd: list[str], done: Path, log: Path) -> float:
    """Run ``cmd`` unless ``done`` exists (then the time recorded beside it); its wall seconds."""
    stamp = done.with_name(done.name + ".seconds")
    if done.exists() and stamp.is_file():
        return float(stamp.read_text())
    t = time.perf_counter()
    with log.open("a") as f:
        f.write("$ " + " ".join(map(str, cmd)) + "\n")
        f.flush()
        subprocess.run([str(c) for c in cmd], check=True, stdout=f, stderr=subprocess.STDOUT)
    seconds = time.perf_counter() - t
    stamp.write_text(f"{seconds:.3f}\n")
    return seconds


def _plain_seeds(count: int, frames: int, start: int) -> list[int]:
    """The first ``count`` seeds from ``start`` whose simulated drive of ``frames`` scans holds no GT loop."""
    from hapose.datasets.sim.drive import sequence_trajectory
    from hapose.eval.loops import gt_loops

    seeds: list[int] = []
    seed = start
    while len(seeds) < count:
        _, _, traj = sequence_trajectory(seed, "00", frames)
        if not len(gt_loops(traj.poses_velo)):
            seeds.append(seed)
        seed += 1
    return seeds


def _evaluate(root: Path, est: Path) -> dict:
    from hapose.pipelines.evaluate import run_evaluate

    res = run_evaluate(root, est, sequences="00", protocol="all").sequences[0].to_dict()
    return {"ate_m": res["ape_aligned"]["translation_m"]["rmse"],
            "t_rel_percent": res["kitti"]["t_rel_percent"], "r_rel_deg_per_100m": res["kitti"]["r_rel_deg_per_100m"],
            "window_ape_t_m": res["windows"]["mean_translation_m"],
            "window_ape_r_rad": res["windows"]["mean_rotation_rad"]}


def _loops_found(out: Path, gt_velo: np.ndarray, T_cam0_velo: np.ndarray) -> dict:
    """The accepted loops against the GT's.

    ``true`` / ``false``: by the GT's definition (:func:`hapose.eval.loops.loop_precision_recall`:
    the two scans' GT positions within 5 m, at the loop closure's own separation of 150 scans);
    ``recall`` over the GT's revisited places. ``wrong``: loops that bent the drive, whose two
    scans' relative pose in the result is further than 0.5 m or 0.02 rad from the GT's (a loop
    between scans 8 m apart that registered right is not a GT loop, and not wrong).
    """
    from hapose.eval.loops import loop_precision_recall
    from hapose.geometry import inverse
    from hapose.registration.icp import correction_size
    from hapose.registration.loops import LoopConfig
    from hapose.trajectories import read_kitti_poses
    from hapose.trajectories.stitch import kitti_camera_to_velo

    run = json.loads((out / "run.json").read_text())
    lc = run["sequences"]["00"]["refine"]["loop_closure"]
    found = [tuple(lp["scans"]) for lp in lc["loops"]]
    scores = loop_precision_recall(np.array(found, dtype=np.int64).reshape(-1, 2), gt_velo,
                                   min_separation=LoopConfig().min_separation, radius=5.0)
    est = kitti_camera_to_velo(read_kitti_poses(out / "00.txt"), T_cam0_velo)
    errors = [correction_size(inverse(est[i]) @ est[j], inverse(gt_velo[i]) @ gt_velo[j]) for i, j in found]
    return {"loops": len(found), "true": scores.true_pairs, "false": scores.found_pairs - scores.true_pairs,
            "wrong": sum(1 for dt, dr in errors if dt > 0.5 or dr > 0.02),
            "worst_loop_error_m": max((dt for dt, _ in errors), default=0.0),
            "recall": scores.recall, "segments": scores.segments, "candidates": lc["candidates"],
            "rejected": lc["rejected"]}


def _sharpness(root: Path, est: Path, out: Path) -> float:
    from hapose.pipelines.map import run_map

    return float(run_map(root, est, "00", out, every=10, sharpness=True, progress=False).sharpness)


def _figure(root: Path, outs: dict[str, Path], loops: list[tuple[int, int]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hapose.trajectories import read_kitti_poses

    fig, ax = plt.subplots(figsize=(8, 8))
    gt = read_kitti_poses(root / "poses" / "00.txt")
    ax.plot(gt[:, 0, 3], gt[:, 2, 3], color="black", lw=1.6, label="ground truth")
    colors = {"kiss-icp": "tab:orange", "hapose": "tab:blue", "hapose+loops": "tab:green", "kiss-slam": "tab:purple"}
    est_loops = None
    for name, out in outs.items():
        est = read_kitti_poses(out / "00.txt")
        ax.plot(est[:, 0, 3], est[:, 2, 3], color=colors.get(name, "gray"), lw=1.0, label=name)
        if name == "hapose+loops":
            est_loops = est
    if est_loops is not None:
        for k, (i, j) in enumerate(loops):
            ax.plot([est_loops[i, 0, 3], est_loops[j, 0, 3]], [est_loops[i, 2, 3], est_loops[j, 2, 3]], color="red",
                    lw=0.8, label="accepted loops" if k == 0 else None)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title("top view, KITTI camera-0 frame")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, required=True, help="drives, stores, runs and the JSON go here (reused)")
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--revisit-drives", type=int, default=4)
    ap.add_argument("--revisits", type=int, default=2)
    ap.add_argument("--plain-drives", type=int, default=2)
    ap.add_argument("--plain-frames", type=int, help="the plain drives' scans (default --frames)")
    ap.add_argument("--seed", type=int, default=40, help="the revisiting drives' seeds: SEED, SEED + 1, ...")
    ap.add_argument("--kiss-slam-python", type=Path, help="a venv's python with kiss-slam 0.0.2 installed")
    ap.add_argument("--prepare-only", action="store_true", help="simulate and preprocess the drives, nothing else")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    from hapose.eval.loops import gt_loops
    from hapose.store import PoseStore

    work = args.work
    work.mkdir(parents=True, exist_ok=True)
    log = work / "commands.log"
    plain_frames = args.plain_frames or args.frames
    drives = [(f"revisit-{k}", args.seed + k, args.revisits, args.frames) for k in range(args.revisit_drives)]
    drives += [(f"plain-{k}", s, 0, plain_frames)
               for k, s in enumerate(_plain_seeds(args.plain_drives, plain_frames, 1000))]
    rows = []
    for label, seed, revisits, frames in drives:
        d = work / label
        d.mkdir(exist_ok=True)
        root, store = d / "kitti", d / "store.zarr"
        sim = [*HAPOSE, "simulate", root, "--sequences", "00", "--frames", frames, "--seed", seed, "--quiet"]
        if revisits:
            sim += ["--revisits", revisits]
        _timed(sim, root / "poses" / "00.txt", log)
        _timed([*HAPOSE, "preprocess", root, store, "--quiet"], store / "zarr.json", log)
        if args.prepare_only:
            continue
        outs = {"hapose+loops": d / "hapose-loops", "hapose": d / "hapose", "kiss-icp": d / "kiss-icp"}
        seconds = {
            "hapose+loops": _timed([*HAPOSE, "predict", store, outs["hapose+loops"], "--refine", "icp", "--quiet"],
                                   outs["hapose+loops"] / "run.json", log),
            "hapose": _timed([*HAPOSE, "predict", store, outs["hapose"], "--refine", "icp", "--loops", "off",
                              "--quiet"], outs["hapose"] / "run.json", log),
            "kiss-icp": _timed([*HAPOSE, "baseline", "kiss-icp", root, outs["kiss-icp"], "--no-kitti-correction",
                                "--quiet"], outs["kiss-icp"] / "run.json", log),
        }
        if args.kiss_slam_python is not None:
            outs["kiss-slam"] = d / "kiss-slam"
            outs["kiss-slam"].mkdir(exist_ok=True)
            runner = Path(__file__).with_name("kiss_slam_runner.py")
            seconds["kiss-slam"] = _timed([args.kiss_slam_python, runner, root, "00", outs["kiss-slam"] / "00.txt"],
                                          outs["kiss-slam"] / "00.txt", log)
        stored = PoseStore(store).sequence("00")
        gt_velo = stored.poses_velo
        truth = gt_loops(gt_velo)
        row = {"drive": label, "seed": seed, "revisits": revisits, "scans": frames, "gt_loop_pairs": len(truth),
               "methods": {}}
        for name, out in outs.items():
            row["methods"][name] = {**_evaluate(root, out), "seconds": seconds[name]}
        row["loops"] = _loops_found(outs["hapose+loops"], gt_velo, stored.T_cam0_velo)
        for name in ("hapose", "hapose+loops"):
            row["methods"][name]["sharpness_m"] = _sharpness(root, outs[name], d / f"map-{name}.ply")
        rows.append(row)
        if label == drives[0][0]:
            run = json.loads((outs["hapose+loops"] / "run.json").read_text())
            accepted = [tuple(lp["scans"]) for lp in run["sequences"]["00"]["refine"]["loop_closure"]["loops"]]
            _figure(root, outs, accepted, work / "top.png")
        print(json.dumps(row), flush=True)

    print("\n| drive | method | ATE (m) | t_rel (%) | r_rel (deg/100 m) | window APE t (m) | s | sharpness (m) |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        for name, m in r["methods"].items():
            sharp = f"{m['sharpness_m']:.4f}" if "sharpness_m" in m else ""
            print(f"| {r['drive']} | {name} | {m['ate_m']:.3f} | {m['t_rel_percent']:.3f} | "
                  f"{m['r_rel_deg_per_100m']:.4f} | {m['window_ape_t_m']:.4f} | {m['seconds']:.1f} | {sharp} |")
    print("\n| drive | GT loop pairs | loops | true | false | wrong | worst (m) | recall | candidates | rejected |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        lp = r["loops"]
        print(f"| {r['drive']} | {r['gt_loop_pairs']} | {lp['loops']} | {lp['true']} | {lp['false']} | {lp['wrong']} | "
              f"{lp['worst_loop_error_m']:.3f} | {lp['recall']:.2f} | {lp['candidates']} | {lp['rejected']} |")
    if args.json:
        args.json.write_text(json.dumps({"drives": rows}, indent=2))


if __name__ == "__main__":
    main()
