"""Refinement against the classical methods: window APE at strides 1-4, whole-drive drift, time.

Methods, side by side on the same scans in one run:

* ``network``: the checkpoint alone (windows of W, stride W - 1, chained);
* ``refine/identity``, ``refine/const-vel``, ``refine/network``: ``--refine icp``
  (:mod:`hapose.registration.refine`) seeded by the identity, by constant velocity (each step
  from the previous refined one) and by the network, each from that one guess only
  (``guesses=()``): what the network's guess is worth;
* ``refine/robust``: ``--refine icp`` as it runs by default, the network's guess and, where it
  registers poorly, the others (:mod:`hapose.registration.guesses`), loops closed;
* ``refine/spoiled``: the same with the network's guess spoiled on every third window (each of
  its steps moved 1-3 m and up to 0.05 rad, as the network is on an unseen highway): what the
  other guesses save;
* ``kiss-icp`` and ``multiway-0.5`` (Open3D multiway at voxel 0.5, serial), on the raw scans;
  ``multiway-0.05`` (the seed paper's voxel) on the real windows at stride 1.

Data: the real KITTI sample (``--kitti``, sequences ``--real``; 03 and 05 were in the bundled
model's training, 07 was not), held-out simulated drives (``--sim-seed``, a seed no training
used) and one long simulated drive for KITTI t_rel / r_rel (network, refine/network, kiss-icp).
Stride k takes every k-th scan. Window APE uses the evaluation's windows of 10 scans (evenly
spaced, up to 100 a drive; a strided real sequence shorter than 10 scans is one window of all
of them) in the KITTI camera frame; time per window divides a method's wall time by the tiling
windows of W with stride W - 1, as ``hapose baseline`` reports it (``refine/network``: the
network's inference and the refinement together; reading the store is left out of both). Every
method first runs once, untimed, on the first real drive: one-off costs of a process (imports,
first calls) would otherwise be spread over the 3 windows of the real drives at stride 1; the
warm-up's times are printed and saved. Stores
use the default preprocessing preset (``fast``). A straight window (GT turning less than the
validation's threshold) counts against a method when its rotation error there exceeds the
identity's (a spurious turn).

Usage: ``python benchmarks/refine.py --work DIR [--checkpoint FILE] [--json out.json]``
(default checkpoint: the bundled model).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

METHODS = ("network", "refine/identity", "refine/const-vel", "refine/network", "refine/robust", "refine/spoiled",
           "kiss-icp", "multiway-0.5")


def _prepare(args):
    from hapose.datasets.sim import simulate_drive
    from hapose.pipelines.preprocess import run_preprocess
    from hapose.preprocess import load_preprocess_config

    fast = load_preprocess_config("fast")
    work = args.work
    data = {"real": (Path(args.kitti), work / "kitti.zarr", args.real.split(","))}
    sim_names = [f"{k:02d}" for k in range(args.sim_drives)]
    data["sim"] = (work / "sim", work / "sim.zarr", sim_names)
    if args.long_frames:
        data["long"] = (work / "long", work / "long.zarr", ["00"])
    for key, (root, store, names) in data.items():
        if key == "sim" and not all((root / "sequences" / n).is_dir() for n in names):
            simulate_drive(root, names, args.sim_frames, args.sim_seed, progress=False)
        if key == "long" and not (root / "sequences" / "00").is_dir():
            simulate_drive(root, ["00"], args.long_frames, args.sim_seed + 1, progress=False)
        run_preprocess(root, store, config=fast, sequences=names, workers=2, progress=False)
    return data


class Runner:
    """The methods on one strided drive: scan indices ``idx`` of a sequence, read once."""

    def __init__(self, engine):
        self.engine, self.window = engine, engine.window

    def read(self, seq, channels, idx):
        # the network's samples and what hapose predict --refine icp registers: the scans and the
        # ground the store keeps
        return self.engine.read(seq, idx, registration_channels=channels, num_workers=0)

    def network(self, inputs):
        t = time.perf_counter()
        poses = self.engine.network_trajectory(inputs.samples)
        return poses, time.perf_counter() - t

    def refine(self, inputs, init_poses, init, robust: bool = False):
        from hapose.registration.loops import LoopConfig
        from hapose.registration.refine import RefineConfig

        # the single-guess seeds as the refinement was before robust guesses and loops came
        cfg = RefineConfig() if robust else RefineConfig(guesses=(), loops=LoopConfig(enabled=False))
        res = self.engine.refine(inputs.registration_rows, init_poses, init=init, config=cfg)
        return res.poses_velo, res.seconds, res.summary()

    @staticmethod
    def baseline(kind: str, raw, idx, real: bool):
        from hapose.baselines import KissICPBaseline, KissICPConfig, MultiwayConfig, Open3DMultiway, SubsetScans

        src = SubsetScans(raw, tuple(int(i) for i in idx))
        if kind == "kiss-icp":
            res = KissICPBaseline(KissICPConfig(kitti_correction=real)).estimate(src)
        else:
            res = Open3DMultiway(MultiwayConfig(voxel_size=float(kind.split("-")[1]))).estimate(src)
        return res.poses_velo, res.seconds


def _warm_up(run: Runner, real) -> dict[str, float]:
    """Each method once on the first real drive, untimed in the results: seconds of the first call."""
    from hapose.datasets.kitti import open_kitti
    from hapose.store import PoseStore

    root, store, names = real
    pstore = PoseStore(store)
    seq = pstore.sequence(names[0])
    idx = np.arange(seq.num_scans)
    raw = open_kitti(root, names[:1])[0]
    out = {}
    t = time.perf_counter()
    inputs = run.read(seq, pstore.channels, idx)
    net, out["network"] = run.network(inputs)
    out["refine"] = run.refine(inputs, net, "poses")[1]
    for m in ("kiss-icp", "multiway-0.5"):
        out[m] = run.baseline(m, raw, idx, True)[1]  # cheap on 10 scans: kept for the same warm-up
    print(f"warm-up on real {names[0]} ({time.perf_counter() - t:.1f} s), first calls: "
          + ", ".join(f"{m} {s:.3f} s" for m, s in out.items()), flush=True)
    return out


def spoiled(poses: np.ndarray, window: int, seed: int) -> np.ndarray:
    """``poses`` re-chained with every step of every third window of ``window`` scans (stride
    ``window - 1``, the network's tiling) moved 1-3 m in a random horizontal direction and turned
    up to 0.05 rad about z: a network as far off as on an unseen highway."""
    from scipy.spatial.transform import Rotation

    from hapose.geometry import inverse, make_se3

    rng = np.random.default_rng(seed)
    steps = [inverse(poses[k]) @ poses[k + 1] for k in range(len(poses) - 1)]
    for k in range(len(steps)):
        if (k // (window - 1)) % 3 == 0:
            a = rng.uniform(0, 2 * np.pi)
            d = rng.uniform(1.0, 3.0)
            steps[k] = steps[k] @ make_se3(Rotation.from_euler("z", rng.uniform(-0.05, 0.05)).as_matrix(),
                                           [d * np.cos(a), d * np.sin(a), 0.0])
    out = [np.eye(4)]
    for S in steps:
        out.append(out[-1] @ S)
    return np.stack(out)


def _window_errors(est_velo, gt_velo, T_cam0_velo, window):
    """Per evaluation window: (APE t, APE r, whether it goes straight, the identity's APE r)."""
    from dataclasses import astuple

    from hapose.eval.protocol import window_errors

    return [astuple(e) for e in window_errors(est_velo, gt_velo, T_cam0_velo, window)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, required=True, help="drives, stores and the JSON go here (reused)")
    ap.add_argument("--checkpoint", type=Path, help="default: the bundled model")
    ap.add_argument("--kitti", default="../shared/kitti")
    ap.add_argument("--real", default="03,05,07")
    ap.add_argument("--sim-seed", type=int, default=2)
    ap.add_argument("--sim-drives", type=int, default=4)
    ap.add_argument("--sim-frames", type=int, default=160)
    ap.add_argument("--long-frames", type=int, default=2000, help="0: no long drive")
    ap.add_argument("--strides", type=int, nargs="+", default=[1, 2, 3, 4])
    ap.add_argument("--paper-multiway", action=argparse.BooleanOptionalAction, default=True,
                    help="multiway at voxel 0.05 on the real windows at stride 1")
    ap.add_argument("--baselines", action=argparse.BooleanOptionalAction, default=True,
                    help="kiss-icp and multiway beside hapose (--no-baselines: hapose's methods only)")
    ap.add_argument("--refine-methods", nargs="+", default=[m for m in METHODS if m.startswith("refine/")],
                    help="the refinement's methods to run (default all)")
    ap.add_argument("--data", nargs="+", default=["real", "sim"], choices=["real", "sim"],
                    help="the windowed drives to run on (default both)")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    import torch

    from hapose.datasets.kitti import open_kitti
    from hapose.eval.metrics import kitti_segment_errors
    from hapose.model import load_checkpoint
    from hapose.pipelines.predict import InferenceEngine
    from hapose.store import PoseStore
    from hapose.trajectories import velo_to_kitti_camera

    torch.set_num_threads(2)
    args.work.mkdir(parents=True, exist_ok=True)
    run = Runner(InferenceEngine(load_checkpoint(args.checkpoint)))
    data = _prepare(args)
    warm_up = _warm_up(run, data["real"])
    rows = []
    for key in args.data:
        root, store, names = data[key]
        pstore = PoseStore(store)
        raws = {s.name: s for s in open_kitti(root, names)}
        for stride in args.strides:
            acc = {m: {"errors": [], "seconds": 0.0, "windows": 0} for m in METHODS + ("multiway-0.05",)}
            for name in names:
                seq = pstore.sequence(name)
                idx = np.arange(0, seq.num_scans, stride)
                gt = seq.poses_velo[idx]
                gt = np.linalg.solve(gt[0], gt)
                tiles = max(1, int(np.ceil((len(idx) - 1) / (run.window - 1))))
                est = {}
                inputs = run.read(seq, pstore.channels, idx)
                est["network"], sec = run.network(inputs)
                out = {"network": sec}
                for m, start, init in (("refine/identity", np.tile(np.eye(4), (len(idx), 1, 1)), "poses"),
                                       ("refine/const-vel", None, "constant-velocity"),
                                       ("refine/network", est["network"], "poses"),
                                       ("refine/robust", est["network"], "poses"),
                                       ("refine/spoiled", spoiled(est["network"], run.window, stride), "poses")):
                    if m in args.refine_methods:
                        est[m], out[m], _ = run.refine(inputs, start, init,
                                                       robust=m in ("refine/robust", "refine/spoiled"))
                for m in ("refine/network", "refine/robust", "refine/spoiled"):
                    if m in out:
                        out[m] += out["network"]  # the method's cost: the network, then ICP
                methods = ["kiss-icp", "multiway-0.5"] + (
                    ["multiway-0.05"] if key == "real" and stride == 1 and args.paper_multiway else [])
                methods = methods if args.baselines else []
                for m in methods:
                    est[m], out[m] = run.baseline(m, raws[name], idx, key == "real")
                for m in est:
                    acc[m]["errors"] += _window_errors(est[m], gt, seq.T_cam0_velo, run.window)
                    acc[m]["seconds"] += out[m]
                    acc[m]["windows"] += tiles
                print(f"  {key} {name} stride {stride}: " + ", ".join(
                    f"{m} {np.mean([e[0] for e in _window_errors(est[m], gt, seq.T_cam0_velo, run.window)]):.3f} m"
                    for m in est), flush=True)
            for m, a in acc.items():
                if a["errors"]:
                    e = np.array(a["errors"])
                    straight = e[:, 2] > 0
                    rows.append({"data": key, "stride": stride, "method": m, "windows": len(e),
                                 "ape_t_m": float(e[:, 0].mean()), "ape_r_rad": float(e[:, 1].mean()),
                                 "worst_t_m": float(e[:, 0].max()),
                                 "straight_windows": int(straight.sum()),
                                 # straight windows on which the method's rotation is worse than no turn at all
                                 "straight_worse_than_identity": int((e[straight, 1] > e[straight, 3]).sum()),
                                 "seconds_per_window": a["seconds"] / a["windows"]})
    drift = []
    if "long" in data:
        root, store, names = data["long"]
        long_store = PoseStore(store)
        seq = long_store.sequence("00")
        raw = open_kitti(root, ["00"])[0]
        idx = np.arange(seq.num_scans)
        gt = velo_to_kitti_camera(seq.poses_velo, seq.T_cam0_velo)
        tiles = int(np.ceil((len(idx) - 1) / (run.window - 1)))
        inputs = run.read(seq, long_store.channels, idx)
        net, t_net = run.network(inputs)
        ref, t_ref, summ = run.refine(inputs, net, "poses")
        rob, t_rob, summ_rob = run.refine(inputs, net, "poses", robust=True)
        kiss, t_kiss = run.baseline("kiss-icp", raw, idx, False)
        methods = (("network", net, t_net), ("refine/network", ref, t_net + t_ref),
                   ("refine/robust", rob, t_net + t_rob), ("kiss-icp", kiss, t_kiss))
        for m, est, sec in methods:
            seg = kitti_segment_errors(velo_to_kitti_camera(est, seq.T_cam0_velo), gt)
            drift.append({"method": m, "scans": len(idx), "t_rel_percent": seg.t_rel_percent,
                          "r_rel_deg_per_100m": seg.r_rel_deg_per_100m, "seconds_per_window": sec / tiles})
        drift.append({"method": "refine/network pairs", **summ})
        drift.append({"method": "refine/robust pairs", **summ_rob})

    print(f"\nrefinement benchmark, checkpoint {args.checkpoint or 'bundled'}")
    print("| data | stride | method | windows | APE t (m) | APE r (rad) | worst t (m) | straight, r > identity's "
          "| s / window |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['data']} | {r['stride']} | {r['method']} | {r['windows']} | {r['ape_t_m']:.4f} | "
              f"{r['ape_r_rad']:.4f} | {r['worst_t_m']:.3f} | {r['straight_worse_than_identity']} of "
              f"{r['straight_windows']} | {r['seconds_per_window']:.3f} |")
    if drift:
        print("\n| long drive | t_rel (%) | r_rel (deg/100 m) | s / window |\n|---|---|---|---|")
        for d in drift:
            if "t_rel_percent" in d:
                print(f"| {d['method']} | {d['t_rel_percent']:.2f} | {d['r_rel_deg_per_100m']:.3f} | "
                      f"{d['seconds_per_window']:.3f} |")
    if args.json:
        args.json.write_text(json.dumps({"warm_up_seconds": warm_up, "windows": rows, "long_drive": drift}, indent=2))


if __name__ == "__main__":
    main()
