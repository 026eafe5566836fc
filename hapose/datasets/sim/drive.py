"""Whole simulated sequences: seeds, argument checks, and writing a drive in the KITTI layout.

A sequence is written into ``sequences/.XX.partial/``; its pose file is moved to
``poses/XX.txt`` and then the folder is renamed to ``sequences/XX`` as the last step. A
``sequences/XX`` folder therefore only ever exists complete; a left-over ``.XX.partial`` (which
KITTI readers ignore) is removed by the next run.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hapose.datasets.kitti import parse_sequences
from hapose.datasets.sim.kitti_files import write_calib, write_poses, write_times
from hapose.datasets.sim.meshes import plan_chunks, scene_mesh
from hapose.datasets.sim.revisits import MIN_REVISIT_GAP_SCANS
from hapose.datasets.sim.route import MAX_SPEED, SCAN_PERIOD, Trajectory, simulate_trajectory
from hapose.datasets.sim.sensor import BeamModel, Raycaster, ScanSetup, cast_scan
from hapose.datasets.sim.streets import StreetGrid, Terrain, make_street_grid, make_terrain
from hapose.errors import ConfigError

logger = logging.getLogger(__name__)

SIM_VERSION = 1  # bump when the same arguments no longer give the same bytes
#: Half the side (m) of the city of a drive with revisits: one size for any number of scans.
REVISIT_GRID_REACH = 4000.0
# The generator every simulate/XX.json has named since the first version; it stays (the module
# moved to hapose.datasets.sim) so that the same arguments keep giving the same bytes.
_GENERATOR = "hapose.datasets.simulate"


@dataclass(frozen=True)
class SimulatedSequence:
    """What :func:`simulate_drive` wrote for one sequence.

    Attributes:
        name: two-digit sequence name.
        sequence_dir: ``ROOT/sequences/XX``.
        num_frames: scans written.
        poses_velo: ``(F, 4, 4)`` GT ``T_velo_0_velo_i`` (what ``open_kitti`` gives back).
        trajectory: the drive in the scene's world frame.
        points_per_scan: ``(F,)`` int64.
        length_m: metres driven.
        scene_seconds: time spent building meshes and Open3D scenes.
        raycast_seconds: time spent casting rays and writing scans.
        num_triangles: triangles over all stretches' scenes.
    """

    name: str
    sequence_dir: Path
    num_frames: int
    poses_velo: np.ndarray
    trajectory: Trajectory
    points_per_scan: np.ndarray
    length_m: float
    scene_seconds: float
    raycast_seconds: float
    num_triangles: int

    @property
    def seconds(self) -> float:
        return self.scene_seconds + self.raycast_seconds


def sequence_seed(seed: int, name: str) -> np.random.SeedSequence:
    """The root of every random choice of sequence ``name`` under ``seed``."""
    return np.random.SeedSequence([int(seed), int(name)])


def _child(ss: np.random.SeedSequence, *key: int) -> np.random.Generator:
    """The generator of ``ss``'s child ``key``: 0 streets, 1 ground, 2 route, (3, i, j) block, (4, k) scan k."""
    return np.random.default_rng(np.random.SeedSequence(ss.entropy, spawn_key=ss.spawn_key + key))


def sequence_trajectory(
    seed: int, name: str, num_frames: int, *, revisits: int = 0
) -> tuple[StreetGrid, Terrain, Trajectory]:
    """The street grid, ground and ego drive of sequence ``name`` (cheap: no meshes, no rays).

    A drive with ``revisits`` gets a city of the same size (``REVISIT_GRID_REACH``) whatever its
    length, so that its first scans do not depend on how many are asked for; ``traj.revisits``
    holds the revisits that end within ``num_frames`` and ``traj.revisit_frames`` the scans
    that hold them all (see :func:`check_simulate_args`).
    """
    ss = sequence_seed(seed, name)
    reach = REVISIT_GRID_REACH if revisits else MAX_SPEED * SCAN_PERIOD * num_frames + 400.0
    grid = make_street_grid(_child(ss, 0), reach)
    terrain = make_terrain(_child(ss, 1))
    traj = simulate_trajectory(grid, terrain, _child(ss, 2), num_frames=num_frames, revisits=revisits)
    return grid, terrain, traj


def _is_count(value: object, least: int) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, np.integer)) and bool(value >= least)


def check_simulate_args(
    out_root: Path, names: list[str], *, num_frames: int, seed: int, overwrite: bool, revisits: int = 0
) -> None:
    """Refuse bad arguments before any work starts.

    With ``revisits``, each sequence's route is planned (cheap: no meshes, no rays) to learn how
    many scans its revisits need.

    Raises:
        ConfigError: ``num_frames < 1``, a negative seed or number of revisits, an ``out_root``
            that is not a folder, a sequence that exists already (without ``overwrite``), or
            fewer frames than a sequence's revisits need.
    """
    if not _is_count(num_frames, 1):
        raise ConfigError(
            f"frames = {num_frames}: a drive needs at least one scan; ask for a positive number of scans (--frames)"
        )
    if not _is_count(seed, 0):
        raise ConfigError(f"seed = {seed}: seeds are non-negative integers; give one such as 0 (--seed)")
    if not _is_count(revisits, 0):
        raise ConfigError(
            f"revisits = {revisits}: the number of revisits is a non-negative integer; give 0 for none (--revisits)"
        )
    if out_root.exists() and not out_root.is_dir():
        raise ConfigError(f"{out_root} is a file; OUT_ROOT must be a folder to hold sequences/ and poses/")
    if not names:
        raise ConfigError("no sequence given; name sequences such as 00,01 or 00-03")
    for n in names:
        seq_dir = out_root / "sequences" / n
        if seq_dir.exists() and not overwrite:
            raise ConfigError(
                f"{seq_dir} exists already; choose another OUT_ROOT or sequence, or pass --overwrite to replace it"
            )
    if revisits:
        needed = {n: sequence_trajectory(seed, n, num_frames, revisits=revisits)[2].revisit_frames for n in names}
        worst = max(needed, key=lambda n: needed[n])
        if needed[worst] > num_frames:
            raise ConfigError(_too_few_frames(revisits, needed[worst], worst, seed, num_frames))


def _too_few_frames(revisits: int, needed: int, name: str, seed: int, num_frames: int) -> str:
    return (
        f"--revisits {revisits} needs at least {needed} frames for sequence {name} with seed {seed}, "
        f"not {num_frames}: each revisit comes {MIN_REVISIT_GAP_SCANS} or more scans after the first pass "
        f"over its street; ask for --frames {needed} or more, or fewer revisits"
    )


def simulate_sequence(
    out_root: Path,
    name: str,
    *,
    num_frames: int,
    seed: int = 0,
    beams: BeamModel | None = None,
    overwrite: bool = False,
    on_scan: Callable[[int], None] | None = None,
    revisits: int = 0,
) -> SimulatedSequence:
    """Simulate and write one sequence (see :func:`simulate_drive`; arguments are not checked here,
    but for frames too few for ``revisits``: a ``ConfigError`` before anything is written)."""
    import open3d as o3d

    beams = beams or BeamModel()
    out_root = Path(out_root)
    t0 = time.perf_counter()
    ss = sequence_seed(seed, name)
    grid, terrain, traj = sequence_trajectory(seed, name, num_frames, revisits=revisits)
    if traj.revisit_frames > num_frames:
        raise ConfigError(_too_few_frames(revisits, traj.revisit_frames, name, seed, num_frames))
    poses_velo = traj.poses_velo

    seq_root = out_root / "sequences"
    final = seq_root / name
    partial = seq_root / f".{name}.partial"
    if partial.exists():
        shutil.rmtree(partial)
    (partial / "velodyne").mkdir(parents=True)
    (out_root / "poses").mkdir(parents=True, exist_ok=True)

    rays = beams.rays()
    cache: dict = {}
    margin = beams.max_range + 5.0
    scene_s, cast_s, ntri = time.perf_counter() - t0, 0.0, 0
    counts = np.zeros(num_frames, dtype=np.int64)
    positions = traj.T_world_velo[:, :3, 3]
    threads = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(1)
    try:
        for start, stop in plan_chunks(positions):
            t1 = time.perf_counter()
            lo, hi = positions[start:stop, :2].min(0) - margin, positions[start:stop, :2].max(0) + margin
            # A drive with revisits sees a place from two stretches: the same ground triangles for both.
            bbox = (lo[0], hi[0], lo[1], hi[1])
            mesh = scene_mesh(grid, terrain, bbox, ss, cache=cache, aligned_ground=bool(revisits))
            setup = ScanSetup(Raycaster(mesh), beams, rays)
            ntri += mesh.triangles.shape[0]
            t2 = time.perf_counter()
            scene_s += t2 - t1
            for k in range(start, stop):
                pts = cast_scan(setup, traj.T_world_velo[k], _child(ss, 4, k))
                pts.tofile(partial / "velodyne" / f"{k:06d}.bin")
                counts[k] = pts.shape[0]
                if on_scan is not None:
                    on_scan(1)
            cast_s += time.perf_counter() - t2
            del setup
    finally:
        o3d.utility.set_max_threads(threads)

    write_calib(partial / "calib.txt")
    write_times(partial / "times.txt", num_frames)
    info_dir = out_root / "simulate"
    info_dir.mkdir(exist_ok=True)
    info = {
        "generator": _GENERATOR,
        "sim_version": SIM_VERSION,
        "sequence": name,
        "seed": int(seed),
        "num_frames": int(num_frames),
        "beam_model": {k: (list(v) if isinstance(v, tuple) else v) for k, v in beams.__dict__.items()},
        "length_m": round(traj.length, 3),
        "mean_points": float(np.round(counts.mean(), 1)),
    }
    if revisits:  # absent for none, as before revisits were made: the same arguments, the same bytes
        info["revisits"] = [r.to_dict() for r in traj.revisits]
    (info_dir / f"{name}.json").write_text(json.dumps(info, indent=2) + "\n")
    tmp_poses = out_root / "poses" / f".{name}.txt.partial"
    write_poses(tmp_poses, poses_velo)
    os.replace(tmp_poses, out_root / "poses" / f"{name}.txt")
    if final.exists():
        shutil.rmtree(final)
    os.replace(partial, final)  # the commit point: sequences/XX appears complete
    return SimulatedSequence(
        name=name,
        sequence_dir=final,
        num_frames=num_frames,
        poses_velo=poses_velo,
        trajectory=traj,
        points_per_scan=counts,
        length_m=traj.length,
        scene_seconds=scene_s,
        raycast_seconds=cast_s,
        num_triangles=ntri,
    )


def simulate_drive(
    out_root: Path | str,
    sequences: Sequence[str] | str = ("00",),
    num_frames: int = 200,
    seed: int = 0,
    *,
    beams: BeamModel | None = None,
    overwrite: bool = False,
    progress: bool | Callable[[int], None] = True,
    revisits: int = 0,
) -> list[SimulatedSequence]:
    """Simulate KITTI-format drives under ``out_root``.

    Each sequence gets its own streets, objects and route, drawn from
    ``SeedSequence([seed, int(name)])``; the same arguments give byte-identical files.

    Args:
        out_root: the KITTI odometry root to write (created if absent).
        sequences: names (``["00", "01"]``) or a selection string (``"00,01"``, ``"00-03"``).
        num_frames: scans per sequence (10 Hz).
        seed: non-negative integer.
        beams: the LiDAR model; the default is the HDL-64E of :class:`BeamModel`.
        overwrite: replace sequences that exist already instead of refusing.
        progress: show a tqdm bar (``True``), nothing (``False``), or call this with each scan count.
        revisits: how many times each route comes back over a stretch of street it drove (at least
            ``MIN_REVISIT_LENGTH`` m, ``MIN_REVISIT_GAP_SCANS`` scans or more after the first pass,
            the same and the opposite direction by turns); recorded in ``simulate/XX.json``. A
            drive with revisits has another city and route than the same seed without.

    Returns:
        One :class:`SimulatedSequence` a sequence, in the order asked.

    Raises:
        ConfigError: bad arguments (see :func:`check_simulate_args`); nothing is written then.
        InvalidDatasetError: a sequence selection string that does not parse.
    """
    out_root = Path(out_root).expanduser()
    # an empty selection parses to None, which the check below refuses as it refuses []
    names = (parse_sequences(sequences) if isinstance(sequences, str) else [f"{int(n):02d}" for n in sequences]) or []
    check_simulate_args(out_root, names, num_frames=num_frames, seed=seed, overwrite=overwrite, revisits=revisits)
    out_root.mkdir(parents=True, exist_ok=True)

    bar = None
    if progress is True:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(names) * num_frames, unit="scan", desc="simulate", smoothing=0.1)
        on_scan = bar.update
    elif callable(progress):
        on_scan = progress
    else:
        on_scan = None
    results = []
    try:
        for name in names:
            results.append(
                simulate_sequence(
                    out_root,
                    name,
                    num_frames=num_frames,
                    seed=seed,
                    beams=beams,
                    overwrite=overwrite,
                    on_scan=on_scan,
                    revisits=revisits,
                )
            )
            logger.info("sequence %s: %d scans, %.0f m", name, num_frames, results[-1].length_m)
    finally:
        if bar is not None:
            bar.close()
    return results
