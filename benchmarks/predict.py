"""Whole-drive prediction: throughput, end-to-end time, and drift against window and stride.

On a simulated drive of ``--frames`` scans (default 1,000; ``hapose simulate``), with a trained
checkpoint (``--checkpoint``, e.g. the cpu preset's RUN_DIR/checkpoints/last.pt):

1. end to end, each stage timed as the CLI runs it: preprocess (sim preset, 2 workers) ->
   ``run_predict`` (chain, W = S + 1 = training window) -> ``run_evaluate`` (all protocols);
   prediction throughput in scans/s (median of ``--repeats`` runs);
2. drift of the stitched trajectory for windows W in ``--windows`` and strides S in {1, W/2, W-1},
   chained and pose-graph fused: KITTI t_rel (%) and r_rel (deg/100 m), whole-trajectory APE
   (anchored) and the end-point error per metre driven, all from one read of the scans.

Usage: ``python benchmarks/predict.py --checkpoint RUN/checkpoints/last.pt [--frames 1000]``
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", type=Path, required=True)
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--windows", type=int, nargs="+", default=[5, 10])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--work", type=Path, help="keep the drive, store and outputs here")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    from hapose.datasets.sim import simulate_drive
    from hapose.eval.evaluation import evaluate_sequence
    from hapose.model import read_checkpoint
    from hapose.pipelines.evaluate import run_evaluate
    from hapose.pipelines.predict import InferenceEngine, predict_windows, run_predict
    from hapose.pipelines.preprocess import run_preprocess
    from hapose.preprocess import load_preprocess_config
    from hapose.store import PoseStore
    from hapose.trajectories import assemble_trajectory, read_kitti_poses

    work = args.work or Path(tempfile.mkdtemp(prefix="hapose-bench-predict-"))
    root, store = work / "kitti", work / "store.zarr"
    seq = "20"
    t = time.perf_counter()
    if not (root / "sequences" / seq).is_dir():
        simulate_drive(root, [seq], args.frames, args.seed, progress=False)
    t_sim = time.perf_counter() - t
    t = time.perf_counter()
    run_preprocess(root, store, config=load_preprocess_config("sim"), workers=2, progress=False)
    t_pre = time.perf_counter() - t

    pred_times = []
    for _ in range(args.repeats):
        t = time.perf_counter()
        rep_out = run_predict(store, args.checkpoint, work / "pred", sequences=[seq], progress=False)
        pred_times.append(time.perf_counter() - t)
    t = time.perf_counter()
    run_evaluate(root, work / "pred", sequences=[seq], protocol="all", json_path=work / "eval.json")
    t_eval = time.perf_counter() - t
    t_pred = statistics.median(pred_times)
    n = rep_out.scans

    engine = InferenceEngine(read_checkpoint(args.checkpoint))
    model = engine.model
    s = PoseStore(store).sequence(seq)
    valid = s.array("scan_ok").astype(bool)
    pts = engine.read(s, np.flatnonzero(valid)).samples
    gt = read_kitti_poses(root / "poses" / f"{seq}.txt")
    path_length = float(np.sum(np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1)))
    rows = []
    for W in args.windows:
        for S in sorted({1, max(1, W // 2), W - 1}):
            t = time.perf_counter()
            starts, outputs = predict_windows(model, pts, W, S, batch_size=16)
            t_inf = time.perf_counter() - t
            for stitch in ("chain", "graph"):
                t = time.perf_counter()
                est = assemble_trajectory(outputs, starts, valid, s.array("timestamps"), s.T_cam0_velo, stitch)
                t_stitch = time.perf_counter() - t
                ev = evaluate_sequence(seq, gt, est, "sequence", 10, 100)
                end = float(np.linalg.norm(est[-1, :3, 3] - gt[-1, :3, 3]))
                rows.append({
                    "window": W, "stride": S, "stitch": stitch, "windows": len(starts),
                    "t_rel_percent": ev.kitti.t_rel_percent, "r_rel_deg_per_100m": ev.kitti.r_rel_deg_per_100m,
                    "ape_anchored_t_rmse": ev.ape_anchored.translation_m.rmse,
                    "end_error_percent": 100 * end / path_length, "inference_s": t_inf, "stitch_s": t_stitch,
                })

    print(f"prediction benchmark: simulated drive of {n} scans ({path_length:.0f} m), checkpoint {args.checkpoint}")
    print(f"  simulate {t_sim:.1f} s | preprocess {t_pre:.1f} s | predict {t_pred:.1f} s "
          f"(median of {args.repeats}, {n / t_pred:.1f} scans/s) | evaluate {t_eval:.1f} s")
    print(f"  end to end preprocess + predict + evaluate: {t_pre + t_pred + t_eval:.1f} s")
    print(
        f"  {'W':>3}{'S':>4} {'stitch':<7}{'windows':>8}{'t_rel %':>9}{'r_rel':>8}{'APE m':>8}"
        f"{'end %':>8}{'infer s':>9}{'stitch s':>9}"
    )
    for r in rows:
        fmt = lambda v, f: (f % v) if v is not None else "-"  # noqa: E731
        print(
            f"  {r['window']:>3}{r['stride']:>4} {r['stitch']:<7}{r['windows']:>8}{fmt(r['t_rel_percent'], '%9.2f')}"
            f"{fmt(r['r_rel_deg_per_100m'], '%8.3f')}{r['ape_anchored_t_rmse']:>8.2f}{r['end_error_percent']:>8.2f}"
            f"{r['inference_s']:>9.2f}{r['stitch_s']:>9.2f}"
        )
    if args.json:
        args.json.write_text(
            json.dumps(
                {
                    "scans": n,
                    "path_m": path_length,
                    "simulate_s": t_sim,
                    "preprocess_s": t_pre,
                    "predict_s": t_pred,
                    "evaluate_s": t_eval,
                    "scans_per_s": n / t_pred,
                    "grid": rows,
                },
                indent=2,
            )
        )


if __name__ == "__main__":
    main()
