"""Simulated KITTI odometry drives: procedural streets, a KITTI-like ego route and an HDL-64E model.

Every drive is written in exactly the KITTI odometry layout (see :mod:`hapose.datasets.kitti`), so
hapose's reader, pykitti, KISS-ICP and evo read it as if it were KITTI::

    ROOT/sequences/XX/velodyne/NNNNNN.bin   float32 x y z reflectance, LiDAR frame
    ROOT/sequences/XX/calib.txt             P0-P3 and Tr (= T_cam0_velo), 12 numbers each
    ROOT/sequences/XX/times.txt             one timestamp (s) a scan, 10 Hz
    ROOT/poses/XX.txt                       GT T_cam0_0_cam0_i = Tr @ T_velo_0_velo_i @ inv(Tr)
    ROOT/simulate/XX.json                   the arguments and model the sequence was made with (and
                                            the scans of its revisits, with --revisits)

The parts are small pure functions, one module each, composed by :func:`simulate_drive`
(:mod:`.drive`):

* :mod:`.streets`: :func:`make_street_grid` / :func:`make_terrain`, a street network (a grid of
  streets 7-10.5 m from kerb to kerb, sidewalks and kerbs, blocks of 70-160 m) on gently rolling
  ground.
* :mod:`.route`: :func:`simulate_trajectory`, a right-hand-traffic route along the streets,
  turning at junctions, with a speed profile of 0-15 m/s (accelerations, braking, stops at some
  junctions, slow turns) and the pitch/roll that slopes, braking and cornering give a car.
* :mod:`.revisits`: :class:`~.revisits.Navigator`, the turns of a route that comes back over
  streets it drove (``revisits=`` of :func:`simulate_drive`), and :class:`Revisit`, where it did.
* :mod:`.scene` / :mod:`.meshes`: :func:`populate_blocks` / :func:`scene_mesh`, what stands along
  the streets, as triangle meshes: facades with windows, doors and balconies at 3-15 m from the
  kerb, parked cars, poles, signs, trees, bushes, walls, fences and hedges. Only the blocks within
  sensor range of the route are built, one Open3D ``RaycastingScene`` per stretch of route
  (:func:`plan_chunks`).
* :mod:`.sensor`: :class:`BeamModel` and :func:`cast_scan`, a Velodyne HDL-64E: 64 beams from +2.0
  to -24.8 deg, 2000 azimuth steps, 120 m range, Gaussian range noise, drop-outs, reflectance from
  the surface class (:mod:`.surfaces`) and the incidence angle.
* :mod:`.kitti_files`: :func:`write_calib` / :func:`write_poses` / :func:`write_times`, the KITTI
  text files.
* :mod:`.export`: :func:`write_cloud_folder` / :func:`write_bag`, a drive (simulated or not) rewritten
  as a folder of point clouds or a ROS bag, the other formats :func:`hapose.datasets.open_drive` reads.

Scans are taken at one pose per scan (no motion distortion); see ``docs/simulate.md`` for what
differs from real KITTI. The same arguments give byte-identical files: every random choice comes
from ``numpy.random.SeedSequence([seed, sequence])`` and its spawned children, and the ray
casting runs on one Open3D thread (TBB ordering must not be able to decide which of two coincident
faces a ray reports).
"""

from hapose.datasets.sim.drive import (
    REVISIT_GRID_REACH,
    SIM_VERSION,
    SimulatedSequence,
    check_simulate_args,
    sequence_seed,
    sequence_trajectory,
    simulate_drive,
    simulate_sequence,
)
from hapose.datasets.sim.export import BAG_KINDS, CLOUD_SUFFIXES, write_bag, write_cloud_folder
from hapose.datasets.sim.kitti_files import T_CAM0_VELO, write_calib, write_poses, write_times
from hapose.datasets.sim.meshes import Mesh, ground_mesh, instances_mesh, plan_chunks, scene_mesh
from hapose.datasets.sim.revisits import MIN_REVISIT_GAP_SCANS, MIN_REVISIT_LENGTH, Revisit
from hapose.datasets.sim.route import MAX_SPEED, SCAN_PERIOD, SENSOR_HEIGHT, Trajectory, simulate_trajectory
from hapose.datasets.sim.scene import BOX, CYLINDER, SPHERE, Instances, populate_blocks
from hapose.datasets.sim.sensor import BeamModel, Raycaster, ScanSetup, cast_scan
from hapose.datasets.sim.streets import StreetGrid, Terrain, make_street_grid, make_terrain
from hapose.datasets.sim.surfaces import CLASS_ID, CLASS_NAMES, CLASSES

__all__ = [
    "BAG_KINDS",
    "BOX",
    "CLASSES",
    "CLOUD_SUFFIXES",
    "CLASS_ID",
    "CLASS_NAMES",
    "CYLINDER",
    "MAX_SPEED",
    "MIN_REVISIT_GAP_SCANS",
    "MIN_REVISIT_LENGTH",
    "REVISIT_GRID_REACH",
    "SCAN_PERIOD",
    "SENSOR_HEIGHT",
    "SIM_VERSION",
    "SPHERE",
    "T_CAM0_VELO",
    "BeamModel",
    "Instances",
    "Mesh",
    "Raycaster",
    "Revisit",
    "ScanSetup",
    "SimulatedSequence",
    "StreetGrid",
    "Terrain",
    "Trajectory",
    "cast_scan",
    "check_simulate_args",
    "ground_mesh",
    "instances_mesh",
    "make_street_grid",
    "make_terrain",
    "plan_chunks",
    "populate_blocks",
    "scene_mesh",
    "sequence_seed",
    "sequence_trajectory",
    "simulate_drive",
    "simulate_sequence",
    "simulate_trajectory",
    "write_bag",
    "write_calib",
    "write_cloud_folder",
    "write_poses",
    "write_times",
]
