"""KISS-SLAM (kiss-slam 0.0.2: KISS-ICP odometry, map_closures loop candidates, g2o) on one KITTI sequence.

Run by the side environment's Python, never hapose's: kiss-slam pulls map_closures 2.2.0, whose
``numpy<2.3`` pin would take hapose's numpy back to 2.2 (issue 26;
``experiments/2026-12-22-slam-libraries/``). So this script imports nothing of hapose:

    /work/venv-slam/bin/python benchmarks/kiss_slam_runner.py KITTI_ROOT SEQ OUT_DIR/SEQ.txt \\
        [--local-map-m 100] [--no-kitti-correction] [--n-scans N]

It drives ``kiss_slam.slam.KissSLAM`` the way kiss-slam's ``SlamPipeline._run_pipeline`` does
(every scan through ``process_scan``, the last local map closed, the fine-grained pose graph
over every scan) with kiss-slam's default configuration, only the local map's size
(``local_mapper.splitting_distance``, 100 m by default) changed by ``--local-map-m``. It skips the
pipeline's writers, which need matplotlib (no dependency of kiss-slam) and, with
``--refuse-scans``, ``map_closures.align_map_to_local_ground`` (gone from map_closures 2.2.0).

Scans are read here (``velodyne/*.bin``, x y z kept) and get kiss-icp's KITTI vertical-angle
correction, as kiss-icp's KITTI loader applies it, unless ``--no-kitti-correction`` (simulated
drives, ``hapose baseline ... --no-kitti-correction``). No point times: kiss-slam's default
(no deskewing), as for KITTI.

Writes, as ``hapose baseline`` does, so ``hapose evaluate GT OUT_DIR`` reads it unchanged:

* ``OUT_FILE``: the poses ``T_cam0_0_cam0_i`` in KITTI format (12 numbers a row, the first the
  identity), the LiDAR poses taken to camera 0 through ``Tr`` of the sequence's ``calib.txt``;
* ``OUT_FILE`` with ``_velo.txt`` for ``.txt``: the LiDAR poses ``T_velo0_veloi``, the same rows;
  a name ``hapose evaluate`` passes over;
* ``OUT_FILE`` with ``.json``: versions, the resolved configuration, wall times, the local maps'
  scan ranges, every closure candidate map_closures proposed and the closures kiss-slam accepted
  (local-map ids and their scan indices).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import re
import sys
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np


def read_T_cam0_velo(calib_file: Path) -> np.ndarray:
    """``(4, 4)`` ``T_cam0_velo`` from the ``Tr:`` row of a KITTI odometry ``calib.txt``."""
    for line in calib_file.read_text().splitlines():
        key, _, values = line.partition(":")
        if key.strip() == "Tr":
            T = np.eye(4)
            T[:3, :4] = np.array(values.split(), dtype=np.float64).reshape(3, 4)
            return T
    raise SystemExit(f"{calib_file}: no 'Tr:' row; a KITTI odometry calib.txt holds T_cam0_velo as 'Tr: 12 numbers'")


def write_kitti(path: Path, poses: np.ndarray) -> None:
    """``(F, 4, 4)`` poses as KITTI rows (the top 3 x 4 of each, row-major)."""
    np.savetxt(path, poses[:, :3, :4].reshape(len(poses), 12), fmt="%.17e")


@contextlib.contextmanager
def stdout_to_stderr():
    """Send what Python and C++ (g2o's iteration log) print to stdout to stderr, so that stdout
    holds this script's one summary line."""
    import os

    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("kitti_root", type=Path, help="KITTI odometry root (sequences/SEQ/velodyne/*.bin, calib.txt)")
    parser.add_argument("sequence", help="sequence name, e.g. 00")
    parser.add_argument("out_file", type=Path, help="KITTI pose file to write, e.g. runs/kiss-slam/00.txt")
    parser.add_argument("--local-map-m", type=float, default=None,
                        help="local map size: local_mapper.splitting_distance in m (kiss-slam's default: 100)")
    parser.add_argument("--no-kitti-correction", action="store_true",
                        help="leave kiss-icp's KITTI vertical-angle correction out (simulated drives)")
    parser.add_argument("--n-scans", type=int, default=None, help="the first N scans only")
    args = parser.parse_args(argv)

    seq_dir = args.kitti_root / "sequences" / args.sequence
    scan_files = sorted((seq_dir / "velodyne").glob("*.bin"))
    if not scan_files:
        print(f"{seq_dir / 'velodyne'}: no *.bin scans; expected a KITTI odometry root holding "
              f"sequences/{args.sequence}/velodyne/", file=sys.stderr)
        return 2
    if not (seq_dir / "calib.txt").is_file():
        print(f"{seq_dir / 'calib.txt'} is missing; it gives Tr (T_cam0_velo) for the camera-frame poses",
              file=sys.stderr)
        return 2
    if args.local_map_m is not None and not args.local_map_m > 0:
        print(f"--local-map-m {args.local_map_m:g}: a local map's size is a positive distance in m", file=sys.stderr)
        return 2
    T_cam0_velo = read_T_cam0_velo(seq_dir / "calib.txt")
    if args.n_scans:
        scan_files = scan_files[: args.n_scans]

    from kiss_icp.pybind import kiss_icp_pybind
    from kiss_slam.config import load_config
    from kiss_slam.slam import KissSLAM
    from tqdm import trange

    config = load_config(None)  # kiss-slam's defaults, voxel size resolved as its CLI does
    if args.local_map_m is not None:
        config.local_mapper.splitting_distance = float(args.local_map_m)

    def read_scan(path: Path) -> np.ndarray:
        pts = np.fromfile(path, dtype=np.float32).reshape(-1, 4)[:, :3].astype(np.float64)
        if args.no_kitti_correction:
            return pts
        return np.asarray(kiss_icp_pybind._correct_kitti_scan(kiss_icp_pybind._Vector3dVector(pts)))

    t0 = time.perf_counter()
    slam = KissSLAM(config)

    # What map_closures proposed and what kiss-slam's ICP check made of it; kiss-slam keeps only
    # the accepted pairs of local-map ids and prints the rest.
    candidates: list[dict] = []
    detector, closer = slam.closer.detector, slam.closer
    best_closure, validate = detector.get_best_closure, closer.validate_closure

    def recorded_best_closure(query_id, points, *rest):
        c = best_closure(query_id, points, *rest)
        candidates.append({"query_map": int(query_id), "ref_map": int(c.source_id), "inliers": int(c.number_of_inliers),
                           "query_map_points": int(len(points))})
        return c

    def recorded_validate(source, target, initial_guess):
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            accepted, pose = validate(source, target, initial_guess)
        m = re.search(r"Overlap: ([0-9.eE+-]+)", out.getvalue())
        candidates[-1].update(accepted=bool(accepted), overlap=float(m.group(1)) if m else None,
                              T_query_ref=np.asarray(pose).tolist())
        return accepted, pose

    detector.get_best_closure, closer.validate_closure = recorded_best_closure, recorded_validate

    map_of_scan = []  # the local map each scan's pose went into (a map's first scan closes the one before)
    t_read = 0.0
    with stdout_to_stderr():  # kiss-slam prints its closures, g2o its iterations
        for idx in trange(len(scan_files), unit=" scans", desc=f"kiss-slam {args.sequence}", file=sys.stderr):
            tr = time.perf_counter()
            points = read_scan(scan_files[idx])
            t_read += time.perf_counter() - tr
            map_of_scan.append(int(slam.local_map_graph.last_id))
            slam.process_scan(points, np.array([]))
        # as SlamPipeline._run_pipeline: close the last local map (a closure query too), drop the empty one it opened
        slam.generate_new_node()
        slam.local_map_graph.erase_last_local_map()
        poses, _ = slam.fine_grained_optimization()
    seconds = time.perf_counter() - t0

    poses_velo = np.asarray(poses, dtype=np.float64)
    if len(poses_velo) != len(scan_files):
        print(f"kiss-slam returned {len(poses_velo)} poses for {len(scan_files)} scans", file=sys.stderr)
        return 1
    poses_velo = np.einsum("ab,kbc->kac", np.linalg.inv(poses_velo[0]), poses_velo)
    poses_velo[0] = np.eye(4)
    poses_cam0 = np.einsum("ab,kbc,cd->kad", T_cam0_velo, poses_velo, np.linalg.inv(T_cam0_velo))
    poses_cam0[0] = np.eye(4)

    # map k's scans: the ones whose pose went into it, and the one its trajectory starts at (the last of map k - 1)
    maps = sorted(set(map_of_scan))
    scans_of_map = {}
    for k in maps:
        idx = [i for i, m in enumerate(map_of_scan) if m == k]
        first = idx[0] - 1 if k > 0 else 0
        scans_of_map[k] = [first, idx[-1]]
    for c in candidates:
        for key in ("query_map", "ref_map"):
            if c[key] in scans_of_map:
                c[key.replace("map", "scans")] = scans_of_map[c[key]]
    closures = []
    for ref, query in slam.closures:
        ref, query = int(ref), int(query)
        closures.append({"ref_map": ref, "query_map": query, "ref_scans": scans_of_map.get(ref),
                         "query_scans": scans_of_map.get(query),
                         # the scans whose poses are the two maps' key poses, which the closure constrains
                         "scan_pair": [scans_of_map[ref][0], scans_of_map[query][0]]})

    args.out_file.parent.mkdir(parents=True, exist_ok=True)
    write_kitti(args.out_file, poses_cam0)
    velo_file = args.out_file.with_name(args.out_file.stem + "_velo.txt")
    write_kitti(velo_file, poses_velo)
    record = {
        "method": "kiss-slam",
        "versions": {p: version(p) for p in ("kiss-slam", "map_closures", "kiss-icp", "numpy", "open3d")},
        "kitti_root": str(args.kitti_root),
        "sequence": args.sequence,
        "num_scans": len(scan_files),
        "kitti_correction": not args.no_kitti_correction,
        "config": config.model_dump(),
        "seconds": seconds,
        "read_seconds": t_read,
        "scans_per_second": len(scan_files) / seconds,
        "local_maps": {str(k): v for k, v in scans_of_map.items()},
        "closures_found": len(closures),
        "closures": closures,
        "candidates": candidates,
        "files": {"cam0": str(args.out_file), "velo": str(velo_file)},
        "frames": "cam0: T_cam0_0_cam0_i through calib.txt's Tr (what hapose evaluate reads); velo: T_velo0_veloi",
    }
    args.out_file.with_suffix(".json").write_text(json.dumps(record, indent=2) + "\n")
    print(f"kiss-slam {args.sequence}: {len(scan_files)} scans in {seconds:.1f} s "
          f"({len(scan_files) / seconds:.1f} scans/s), {len(scans_of_map)} local maps, "
          f"{len(candidates)} closure queries, {len(closures)} closures accepted -> {args.out_file}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
