"""The LiDAR: a Velodyne HDL-64E beam model and ray casting against a scene mesh."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from hapose.datasets.sim.meshes import Mesh
from hapose.datasets.sim.surfaces import EXTRA_DROPOUT, NOISE_MULTIPLIER

if TYPE_CHECKING:
    import open3d as o3d


def o3d_tensor(a: np.ndarray) -> o3d.core.Tensor:
    """``a`` copied into an Open3D tensor of its own dtype on the CPU: ``o3d.core.Tensor(a)`` with
    the dtype and device it defaults to spelled out, which open3d's type stubs require."""
    import open3d as o3d

    return o3d.core.Tensor(a, getattr(o3d.core, a.dtype.name), o3d.core.Device("CPU:0"))


@dataclass(frozen=True)
class BeamModel:
    """A Velodyne HDL-64E, approximated.

    The real sensor has an upper block of 32 lasers at about 1/3 deg spacing (+2.0 to -8.33 deg)
    and a lower block of 32 at about 1/2 deg (-8.83 to -24.8 deg), each laser with its own
    calibrated angle and mounting offset. Here the blocks are evenly spaced, and every laser of a
    block emits from one point on the LiDAR's z axis, ``block_heights`` above the frame origin
    (the calibration's vertical offset). That offset is why KITTI's elevation angles, computed
    from the origin, sit up to 2-3 deg above the beam angles for near returns.

    Attributes:
        elevations_deg: ``(B,)`` beam elevations, top first.
        num_azimuth: azimuth steps per revolution (the HDL-64E gives about 2000 at 10 Hz).
        max_range: returns farther than this are dropped (m).
        min_range: returns nearer than this are dropped (m), as the KITTI driver does.
        range_sigma: Gaussian range noise (m); porous classes scale it (see ``CLASSES``).
        dropout: probability that any return is lost.
        grazing_dropout: extra loss probability at grazing incidence (|cos| -> 0).
        far_dropout: extra loss probability at ``max_range``, growing with (range/max)^2.
        reflectance_sigma: Gaussian noise on reflectance before clipping to [0, 1].
        block_heights: ``(upper, lower)`` emission height (m) of each 32-laser block above the
            LiDAR origin.
        ego_box: ``((xmin, xmax), (ymin, ymax), (zmin, zmax))`` in the LiDAR frame (m): the roof
            and body of the ego car, which hide the lowest beams ahead, behind and to the sides.
            Rays that meet it are never cast (KITTI has no returns from its own car).
    """

    elevations_deg: tuple[float, ...] = tuple(
        np.concatenate([np.linspace(2.0, -8.33, 32), np.linspace(-8.83, -24.8, 32)]).round(4).tolist()
    )
    num_azimuth: int = 2000
    max_range: float = 120.0
    min_range: float = 2.5
    range_sigma: float = 0.02
    dropout: float = 0.02
    grazing_dropout: float = 0.5
    far_dropout: float = 0.3
    reflectance_sigma: float = 0.03
    block_heights: tuple[float, float] = (0.20, 0.15)
    ego_box: tuple[tuple[float, float], ...] = ((-1.6, 1.35), (-1.0, 1.0), (-3.0, -0.5))

    @property
    def num_beams(self) -> int:
        return len(self.elevations_deg)

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """Origins and unit directions ``(R, 3)`` each, LiDAR frame, of the rays the ego car does
        not block, in the order of :meth:`directions`."""
        o, d = self.emitters(), self.directions()
        lo = np.array([b[0] for b in self.ego_box])
        hi = np.array([b[1] for b in self.ego_box])
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo - o) / d, (hi - o) / d
        t_near = np.nanmax(np.minimum(t1, t2), axis=1)
        t_far = np.nanmin(np.maximum(t1, t2), axis=1)
        blocked = (t_far >= np.maximum(t_near, 0.0))
        return o[~blocked], d[~blocked]

    def emitters(self) -> np.ndarray:
        """Ray origins in the LiDAR frame, ``(B * A, 3)``, in the order of :meth:`directions`."""
        half = self.num_beams // 2
        z = np.where(np.arange(self.num_beams) < half, self.block_heights[0], self.block_heights[1])
        o = np.zeros((self.num_beams, self.num_azimuth, 3))
        o[..., 2] = z[:, None]
        return o.reshape(-1, 3)

    def directions(self) -> np.ndarray:
        """Unit ray directions in the LiDAR frame, ``(B * A, 3)``, beam-major, azimuth from +x
        clockwise seen from above (the spin direction of the HDL-64E)."""
        el = np.radians(np.asarray(self.elevations_deg, dtype=np.float64))[:, None]
        az = -2.0 * np.pi * np.arange(self.num_azimuth, dtype=np.float64)[None, :] / self.num_azimuth
        el, az = np.broadcast_arrays(el, az)
        d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1)
        return d.reshape(-1, 3)


class Raycaster:
    """One Open3D ``RaycastingScene`` over a :class:`Mesh`."""

    def __init__(self, mesh: Mesh):
        import open3d as o3d

        self.mesh = mesh
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(
            o3d_tensor(mesh.vertices.astype(np.float32)),
            o3d_tensor(mesh.triangles.astype(np.uint32)),
        )
        # Embree builds its BVH on the first query; do it here so scene time is counted as such.
        self.scene.cast_rays(o3d_tensor(np.array([[0, 0, 0, 0, 0, -1]], dtype=np.float32)))

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cast rays given in world coordinates, ``(R, 3)`` origins and unit directions.

        Returns:
            ``t (R,)`` float64 distance (inf for no hit), ``tri (R,)`` int64 triangle id (-1 none),
            ``normal (R, 3)`` float64 unit face normal.
        """
        rays = np.concatenate([origins - self.mesh.origin, directions], axis=1).astype(np.float32)
        ans = self.scene.cast_rays(o3d_tensor(rays))
        t = ans["t_hit"].numpy().astype(np.float64)
        tri = ans["primitive_ids"].numpy().astype(np.int64)
        tri[~np.isfinite(t)] = -1
        return t, tri, ans["primitive_normals"].numpy().astype(np.float64)


@dataclass(frozen=True)
class ScanSetup:
    """What stays fixed while the scans of one stretch of route are cast.

    Attributes:
        raycaster: the stretch's scene.
        beams: the LiDAR model.
        rays_velo: ``beams.rays()``, computed once: ``(R, 3)`` origins and ``(R, 3)`` unit
            directions in the LiDAR frame.
    """

    raycaster: Raycaster
    beams: BeamModel
    rays_velo: tuple[np.ndarray, np.ndarray]


def cast_scan(setup: ScanSetup, T_world_velo: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One revolution of the beam model from a single pose (no motion distortion).

    Args:
        setup: the scene, beam model and rays.
        T_world_velo: ``(4, 4)`` the LiDAR pose in the scene's world frame.
        rng: this scan's stream; three ``(R,)`` draws whatever the rays hit.

    Returns:
        ``(N, 4)`` float32 x, y, z in the LiDAR frame (m) and reflectance in [0, 1].
    """
    raycaster, beams = setup.raycaster, setup.beams
    o_velo, d_velo = setup.rays_velo
    n = d_velo.shape[0]
    R, p = T_world_velo[:3, :3], T_world_velo[:3, 3]
    d_world = d_velo @ R.T
    t, tri, normal = raycaster.cast(o_velo @ R.T + p, d_world)
    # Draw every random number for every ray, hit or not, so the stream never depends on geometry.
    noise = rng.standard_normal(n)
    u_drop = rng.uniform(size=n)
    refl_noise = rng.standard_normal(n)
    hit = (tri >= 0) & (t <= beams.max_range)
    tri_c = np.where(hit, tri, 0)
    cls = raycaster.mesh.cls[tri_c]
    cos_inc = np.abs(np.einsum("ij,ij->i", normal, d_world))
    cos_inc = np.clip(np.nan_to_num(cos_inc, nan=0.0), 0.0, 1.0)
    tf = np.where(hit, t, 0.0)
    p_drop = (
        beams.dropout
        + EXTRA_DROPOUT[cls]
        + beams.grazing_dropout * np.clip((0.15 - cos_inc) / 0.15, 0.0, 1.0)
        + beams.far_dropout * (tf / beams.max_range) ** 2
    )
    r = tf + beams.range_sigma * NOISE_MULTIPLIER[cls] * noise
    keep = hit & (u_drop >= p_drop) & (r >= beams.min_range) & (r <= beams.max_range)
    refl = raycaster.mesh.refl[tri_c] * (0.45 + 0.55 * cos_inc) + beams.reflectance_sigma * refl_noise
    out = np.empty((int(keep.sum()), 4), dtype=np.float32)
    out[:, :3] = (o_velo[keep] + r[keep, None] * d_velo[keep]).astype(np.float32)
    out[:, 3] = np.clip(refl[keep], 0.0, 1.0).astype(np.float32)
    return out
