"""What ``hapose simulate --revisits N`` drives are like, over seeds 0-39 of sequence 00 (no scans cast).

``.venv/bin/python experiments/2026-12-22-revisit-drives/revisit_frames.py > revisit_frames_output.txt``

For N = 1, 2, 3 and each seed: the frames the revisits need (``Trajectory.revisit_frames``, what
the error line names), then, on a drive of exactly that many frames, each revisit's gap to its
first pass (scans), the share of its scans that ``gt_loops`` (300 scans, 5 m) pairs with a scan
of the first pass, the median heading difference of those pairs, and the median distance of the
way back from the first pass's line (the same lane, or the other one).
"""

from __future__ import annotations

import time

import numpy as np

from hapose.datasets.sim import sequence_trajectory
from hapose.eval.loops import gt_loops

SEEDS = range(40)


def off_path(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    a, b = path[:-1], path[1:]
    ab = b - a
    t = np.clip(np.einsum("nmk,mk->nm", points[:, None] - a, ab) / np.maximum((ab**2).sum(1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(points[:, None] - (a + t[..., None] * ab), axis=2).min(axis=1)


def q(x) -> str:
    x = np.asarray(x, dtype=float)
    return f"min {x.min():.4g}  median {np.median(x):.4g}  p90 {np.percentile(x, 90):.4g}  max {x.max():.4g}"


for n in (1, 2, 3):
    needed, seconds, rows = [], [], {"same": [], "opposite": []}
    for seed in SEEDS:
        t0 = time.perf_counter()
        frames = sequence_trajectory(seed, "00", 100, revisits=n)[2].revisit_frames
        seconds.append(time.perf_counter() - t0)
        needed.append(frames)
        tr = sequence_trajectory(seed, "00", frames, revisits=n)[2]
        assert len(tr.revisits) == n, (seed, n)
        pairs = gt_loops(tr.poses_velo)
        yaw = np.arctan2(tr.T_world_velo[:, 1, 0], tr.T_world_velo[:, 0, 0])
        xy = tr.T_world_velo[:, :2, 3]
        for r in tr.revisits:
            (a, b), (c, d) = r.scans, r.first_pass
            back = pairs[(pairs[:, 1] >= a) & (pairs[:, 1] < b) & (pairs[:, 0] >= c) & (pairs[:, 0] < d)]
            turn = np.degrees(np.median(np.abs(np.angle(np.exp(1j * (yaw[back[:, 1]] - yaw[back[:, 0]]))))))
            rows[r.direction].append(
                (a - (d - 1), np.unique(back[:, 1]).size / (b - a), turn, np.median(off_path(xy[a:b], xy[c:d])), b - a)
            )
    print(f"--revisits {n}: frames needed  {q(needed)}  (planning: {np.mean(seconds):.2f} s a drive)")
    for direction, got in rows.items():
        if not got:
            continue
        g = np.array(got)
        print(f"  {direction:8s} revisits: {len(g)}")
        print(f"    gap to the first pass (scans)        {q(g[:, 0])}")
        print(f"    scans of the way back on a GT loop   {q(g[:, 1])}")
        print(f"    median heading difference (deg)      {q(g[:, 2])}")
        print(f"    median distance from first pass (m)  {q(g[:, 3])}")
        print(f"    scans on the stretch                 {q(g[:, 4])}")
