"""Lidar: one ``mj_multiRay`` per car per control step, with hit classification.

The car model carries ``n_rays`` rangefinder sites fanned from the car's extreme left to its
extreme right (see :mod:`mjrace.vehicle`). MuJoCo would evaluate rangefinder *sensors* at every
physics step; the policy needs ranges only at the control rate, so :class:`Lidar` casts all rays
of a car in one ``mj_multiRay`` call from the sites' frames after the last substep. Rays only see
the visual wall meshes and the car chassis boxes (geom groups
:data:`~mjrace.collision.GROUP_WALL_RAY` and :data:`~mjrace.collision.GROUP_CAR_RAY`), and each
hit is classified by the geom it ended on: :data:`HIT_NONE`, :data:`HIT_WALL` or
:data:`HIT_OPPONENT`.

By default (``LidarConfig.scene = "ray"``) the rays are cast in a small dedicated model, the
:class:`~mjrace.sim.ray_scene.RayScene` (short wall pieces and one box per car), which gives the
same ranges to the last bit about twice as fast; ``scene = "race"`` casts in the race model
itself, the reference the tests and the bench compare with.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from mjrace.collision import ray_geomgroup
from mjrace.errors import ConfigError
from mjrace.sim.ray_scene import HIT_NONE, HIT_OPPONENT, HIT_WALL, RayScene, RaySceneConfig

__all__ = ["HIT_NONE", "HIT_OPPONENT", "HIT_WALL", "SCENES", "Lidar", "LidarConfig"]

#: Where :class:`Lidar` casts: the dedicated ray scene, or the race model (the reference).
SCENES = ("ray", "race")


@dataclass(frozen=True)
class LidarConfig:
    """The lidar: number of rays, field of view, range, noise and the reward's ray subsets.

    Attributes:
        n_rays: rays per car, fanned evenly over ``fov_deg`` from the car's left to its right
            (ray 0 leftmost). The observation has one entry per ray, so its size follows
            (``gym.make("mjrace/HeadToHead-v0", lidar={"n_rays": 1080})``). The paper uses 32.
        fov_deg: angular span in degrees from the leftmost to the rightmost ray (180: from the
            extreme left to the extreme right, as in the paper; up to 360).
        range_m: maximum range; rays that hit nothing closer report this distance.
        noise_std_m: standard deviation of Gaussian range noise (0: exact). Noisy ranges are
            clipped to ``[0, range_m]``; the hit class is not affected.
        n_reward_rays: number of rays, evenly spread over the fan, that the wall/opponent
            reward terms look at (the paper uses 9). Ignored when ``reward_rays`` is given.
        reward_rays: explicit indices of the reward rays (0 is the leftmost ray).
        front_cone_deg: reward rays within this angle of straight ahead are "front" rays, which
            carry the extra opponent penalty (the paper's set phi).
        scene: where the rays are cast: ``"ray"``, the small
            :class:`~mjrace.sim.ray_scene.RayScene` (the default, about twice as fast), or
            ``"race"``, the race model itself (the reference: the same ranges and classes).
        ray_scene: how the ray scene cuts the walls (``scene = "ray"`` only).
    """

    n_rays: int = 32
    fov_deg: float = 180.0
    range_m: float = 20.0
    noise_std_m: float = 0.0
    n_reward_rays: int = 9
    reward_rays: tuple[int, ...] | None = None
    front_cone_deg: float = 30.0
    scene: str = "ray"
    ray_scene: RaySceneConfig = field(default_factory=RaySceneConfig)

    def __post_init__(self) -> None:
        if self.scene not in SCENES:
            raise ConfigError(f"LidarConfig.scene must be one of {SCENES}, got {self.scene!r}")
        if isinstance(self.n_rays, bool) or int(self.n_rays) != self.n_rays or self.n_rays < 1:
            raise ConfigError(f"LidarConfig.n_rays must be a positive integer, got {self.n_rays!r}")
        if not (0.0 <= self.fov_deg <= 360.0):
            raise ConfigError(f"LidarConfig.fov_deg must be in [0, 360], got {self.fov_deg!r}")
        if self.range_m <= 0:
            raise ConfigError(f"LidarConfig.range_m must be positive, got {self.range_m}")
        if self.noise_std_m < 0:
            raise ConfigError(f"LidarConfig.noise_std_m must be >= 0, got {self.noise_std_m}")


class Lidar:
    """Casts and classifies the rays of every car of a world.

    Args:
        world: a :class:`~mjrace.sim.world.World` (uses ``model``, ``data``, ``track``,
            ``lidar_site_ids``, ``car_body_ids``, ``chassis_geom_ids``, ``ray_wall_geom_ids``).
        config: range, noise, reward subsets, scene.
        scene: overrides ``config.scene`` (``Lidar(world, scene="race")``: the reference).

    Attributes:
        n_rays: rays per car.
        angles: ``(n_rays,)`` ray angles in the car frame (radians, positive to the left).
        reward_rays: indices of the reward rays; ``front_mask`` marks the front ones among them.
        scene: ``"ray"`` or ``"race"``.
        ray_scene: the :class:`~mjrace.sim.ray_scene.RayScene` (``None`` for ``"race"``).
    """

    def __init__(self, world, config: LidarConfig | None = None, scene: str | None = None) -> None:
        self.world = world
        self.config = config or LidarConfig()
        self.scene = self.config.scene if scene is None else scene
        if self.scene not in SCENES:
            raise ConfigError(f"Lidar scene must be one of {SCENES}, got {self.scene!r}")
        m = world.model
        self._model = m  # the race model: the sites (and, for scene "race", the cast)
        self._data = world.data
        self.site_ids = np.asarray(world.lidar_site_ids, dtype=int)
        self.n_cars, self.n_rays = self.site_ids.shape
        if self.n_rays != self.config.n_rays:
            raise ConfigError(
                f"LidarConfig.n_rays is {self.config.n_rays} but the world's cars carry "
                f"{self.n_rays} lidar sites: build the World with "
                f"lidar=LidarLayout(n_rays={self.config.n_rays}) (RaceCore does)"
            )
        self._bodies = np.asarray(world.car_body_ids, dtype=int)
        self._geomgroup = ray_geomgroup()
        self.ray_scene: RayScene | None = None
        if self.scene == "ray":
            self.ray_scene = RayScene(world, self.config.ray_scene)
            self._cast_model, self._cast_data = self.ray_scene.model, self.ray_scene.data
            cast_bodies = self.ray_scene.body_ids
            self._geom_class = self.ray_scene.geom_class
        else:
            self._cast_model, self._cast_data = m, world.data
            cast_bodies = self._bodies
            # hit class by geom id, one extra last entry so that geom id -1 (no hit) reads NONE
            cls = np.zeros(m.ngeom + 1, dtype=np.int8)
            cls[np.asarray(world.ray_wall_geom_ids, dtype=int)] = HIT_WALL
            cls[np.asarray(world.chassis_geom_ids, dtype=int)] = HIT_OPPONENT
            cls[-1] = HIT_NONE
            self._geom_class = cls
        # per-car rows of contiguous buffers: mj_multiRay writes car c's rays into row c
        self._geomid = np.zeros((self.n_cars, self.n_rays), dtype=np.int32)
        self._dist = np.zeros((self.n_cars, self.n_rays))
        self._vec = np.zeros((self.n_cars, self.n_rays, 3))
        self._sid_flat = self.site_ids.ravel()
        # the sites of all cars are usually one contiguous block: a slice then beats fancy indexing
        first = int(self._sid_flat[0])
        if np.array_equal(self._sid_flat, np.arange(first, first + self._sid_flat.size)):
            self._sid_index: slice | np.ndarray = slice(first, first + self._sid_flat.size)
        else:
            self._sid_index = self._sid_flat
        self._origin_sids = self.site_ids[:, 0].copy()
        self._body_list = [int(b) for b in cast_bodies]  # bodyexclude, in the cast model
        self.ranges = np.full((self.n_cars, self.n_rays), self.config.range_m)
        self.hits = np.zeros((self.n_cars, self.n_rays), dtype=np.int8)
        # Ray angles in the car frame, from the site frames at the model's reference pose.
        self.angles = self._site_angles()
        if self.config.reward_rays is not None:
            rr = np.asarray(self.config.reward_rays, dtype=int)
            if rr.size == 0 or rr.min() < 0 or rr.max() >= self.n_rays:
                raise ConfigError(
                    f"LidarConfig.reward_rays must be indices in [0, {self.n_rays}), got {rr.tolist()}"
                )
        else:
            k = min(self.config.n_reward_rays, self.n_rays)
            rr = np.unique(np.round(np.linspace(0, self.n_rays - 1, k)).astype(int))
        self.reward_rays = rr
        self.front_mask = np.abs(self.angles[rr]) <= np.deg2rad(self.config.front_cone_deg)
        self._same_origin = self._check_same_origin()

    def _site_angles(self) -> np.ndarray:
        m = self._model
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        ang = np.zeros(self.n_rays)
        body = self._bodies[0]
        rb = d.xmat[body].reshape(3, 3)
        for k, sid in enumerate(self.site_ids[0]):
            z = d.site_xmat[sid].reshape(3, 3)[:, 2]
            local = rb.T @ z
            ang[k] = np.arctan2(local[1], local[0])
        return ang

    def _check_same_origin(self) -> bool:
        m = self._model
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        pos = d.site_xpos[self.site_ids]
        return bool(np.all(np.abs(pos - pos[:, :1]) < 1e-9))

    def scan(self, rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Cast every car's rays at the current state.

        Returns:
            ``(ranges, hits)``: ``(n_cars, n_rays)`` distances in metres (``range_m`` where
            nothing is hit) and hit classes (:data:`HIT_NONE`, :data:`HIT_WALL`,
            :data:`HIT_OPPONENT`). The arrays are reused between calls: copy to keep them.
        """
        d = self._data  # the race data: the lidar sites
        m_cast, d_cast = self._cast_model, self._cast_data
        if self.ray_scene is not None:
            self.ray_scene.sync()
        rng_m = self.config.range_m
        # ray directions: the z axes of every lidar site (column 2 of the row-major xmat)
        self._vec.reshape(-1, 3)[:] = d.site_xmat[self._sid_index, 2::3]
        if self._same_origin:
            origins = d.site_xpos[self._origin_sids]
            for c, body in enumerate(self._body_list):
                mujoco.mj_multiRay(
                    m_cast, d_cast, origins[c], self._vec[c].reshape(-1), self._geomgroup, 1,
                    body, self._geomid[c], self._dist[c], None, self.n_rays, rng_m,
                )
        else:
            gid = np.zeros(1, dtype=np.int32)
            for c, body in enumerate(self._body_list):
                for k, sid in enumerate(self.site_ids[c]):
                    self._dist[c, k] = mujoco.mj_ray(
                        m_cast, d_cast, d.site_xpos[sid], self._vec[c, k], self._geomgroup, 1,
                        body, gid,
                    )
                    self._geomid[c, k] = gid[0]
        # a hit past the range (the cutoff culls by bounding sphere) counts as no hit
        self._geomid[self._dist > rng_m] = -1
        miss = self._geomid < 0
        np.copyto(self.ranges, self._dist)
        self.ranges[miss] = rng_m
        np.take(self._geom_class, self._geomid, out=self.hits)
        if self.config.noise_std_m > 0 and rng is not None:
            noise = rng.normal(0.0, self.config.noise_std_m, self.ranges.shape)
            np.clip(self.ranges + noise, 0.0, rng_m, out=self.ranges)
        return self.ranges, self.hits
