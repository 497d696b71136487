"""Lidar scans: ranges and hit classes against geometry, one ray at a time, noise and errors."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from mjrace.errors import ConfigError
from mjrace.sim.lidar import HIT_NONE, HIT_OPPONENT, HIT_WALL, Lidar, LidarConfig
from mjrace.sim.world import World
from mjrace.tracks import get_track


@pytest.fixture(scope="module")
def oval_world():
    w = World(get_track("oval"), ["h2h", "h2h"])
    yield w
    w.close()


def _pose_on_track(track, s: float, e: float, heading_offset: float = 0.0) -> list[float]:
    x, y = track.to_cartesian(s, e)
    return [float(x), float(y), float(track.heading(s)) + heading_offset, 0.0]


def _ray_by_ray(world: World, lidar: Lidar) -> tuple[np.ndarray, np.ndarray]:
    """The same scan with one ``mj_ray`` per ray in the race model (the reference for the
    batched path and for the ray scene)."""
    m, d = world.model, world.data
    cls = {int(g): HIT_WALL for g in world.ray_wall_geom_ids}
    cls.update({int(g): HIT_OPPONENT for g in world.chassis_geom_ids})
    ranges = np.full(lidar.site_ids.shape, lidar.config.range_m)
    hits = np.zeros(lidar.site_ids.shape, dtype=np.int8)
    gid = np.zeros(1, dtype=np.int32)
    for c, sids in enumerate(lidar.site_ids):
        for k, sid in enumerate(sids):
            dist = mujoco.mj_ray(m, d, d.site_xpos[sid], d.site_xmat[sid].reshape(3, 3)[:, 2],
                                 lidar._geomgroup, 1, int(world.car_body_ids[c]), gid)
            if gid[0] >= 0 and 0 <= dist <= lidar.config.range_m:
                ranges[c, k] = dist
                hits[c, k] = cls[int(gid[0])]
    return ranges, hits


def test_side_rays_see_the_walls_and_front_rays_the_opponent(oval_world) -> None:
    w = oval_world
    track = w.track
    s0 = 20.0
    w.reset(poses=[_pose_on_track(track, s0, 0.0), _pose_on_track(track, s0 + 6.0, 0.0)])
    lidar = Lidar(w, LidarConfig(range_m=20.0))
    ranges, hits = lidar.scan()
    ego_left, ego_right = ranges[0, 0], ranges[0, -1]
    # the leftmost and rightmost rays point along the track normal at the car's centre
    assert hits[0, 0] == HIT_WALL and hits[0, -1] == HIT_WALL
    assert ego_left == pytest.approx(float(track.width_left(s0)), abs=0.15)
    assert ego_right == pytest.approx(float(track.width_right(s0)), abs=0.15)
    # straight ahead: the opponent, 6 m minus the chassis half-lengths away
    mid = int(np.argmin(np.abs(lidar.angles)))
    assert hits[0, mid] == HIT_OPPONENT
    assert 6.0 - 2 * w.cars[0].length < ranges[0, mid] < 6.0
    # the car ahead sees no opponent (it is behind it, outside the fan)
    assert not np.any(hits[1] == HIT_OPPONENT)


def test_batched_scan_equals_ray_by_ray(oval_world) -> None:
    w = oval_world
    track = w.track
    rng = np.random.default_rng(3)
    lidar = Lidar(w, LidarConfig(range_m=8.0))
    n_opp = n_none = 0
    for _ in range(15):
        s = rng.uniform(0.0, track.length)
        w.reset(poses=[_pose_on_track(track, s, rng.uniform(-2, 2), rng.uniform(-0.6, 0.6)),
                       _pose_on_track(track, s + rng.uniform(3, 9), rng.uniform(-2, 2))])
        ranges, hits = lidar.scan()
        ref_r, ref_h = _ray_by_ray(w, lidar)
        assert np.allclose(ranges, ref_r, atol=1e-9)
        assert np.array_equal(hits, ref_h)
        assert np.all((ranges >= 0) & (ranges <= 8.0))
        assert np.all(ranges[hits == HIT_NONE] == 8.0)
        n_opp += int(np.sum(hits == HIT_OPPONENT))
        n_none += int(np.sum(hits == HIT_NONE))
    assert n_opp > 0 and n_none > 0  # the poses exercised every hit class


def test_open_ground_hits_nothing_and_noise_is_seeded() -> None:
    with World(None, ["h2h"]) as w:
        w.reset(poses=[[0.0, 0.0, 0.3, 0.0]])
        ranges, hits = Lidar(w, LidarConfig(range_m=15.0)).scan()
        assert np.all(hits == HIT_NONE) and np.all(ranges == 15.0)
    track = get_track("oval")
    with World(track, ["h2h"]) as w:
        w.reset(poses=[_pose_on_track(track, 10.0, 1.0)])
        exact = Lidar(w).scan()[0].copy()
        noisy = Lidar(w, LidarConfig(noise_std_m=0.3))
        a = noisy.scan(np.random.default_rng(7))[0].copy()
        b = noisy.scan(np.random.default_rng(7))[0].copy()
        assert np.array_equal(a, b) and not np.allclose(a, exact)
        assert np.all((a >= 0.0) & (a <= noisy.config.range_m))
        assert abs(float(np.std(a - exact))) == pytest.approx(0.3, rel=0.6)


def test_reward_rays_and_front_cone() -> None:
    with World(None, ["h2h"]) as w:
        lidar = Lidar(w)
        assert lidar.reward_rays.tolist() == [0, 4, 8, 12, 16, 19, 23, 27, 31]
        front = lidar.reward_rays[lidar.front_mask]
        assert np.all(np.abs(lidar.angles[front]) <= math.radians(30.0))
        assert 0 < front.size < lidar.reward_rays.size
        assert Lidar(w, LidarConfig(reward_rays=(3, 5))).reward_rays.tolist() == [3, 5]
        with pytest.raises(ConfigError, match="reward_rays"):
            Lidar(w, LidarConfig(reward_rays=(40,)))
    with pytest.raises(ConfigError, match="range_m"):
        LidarConfig(range_m=0.0)
    with pytest.raises(ConfigError, match="noise_std_m"):
        LidarConfig(noise_std_m=-1.0)


def test_ray_count_and_fov_are_env_options() -> None:
    import gymnasium as gym

    import mjrace  # noqa: F401 - registers the envs
    from mjrace.task.observation import OBS_FIELDS

    env = gym.make("mjrace/HeadToHead-v0", track="oval", opponent=None, lidar={"n_rays": 1080})
    u = env.unwrapped
    assert env.observation_space.shape == (len(OBS_FIELDS) + 1080,)
    assert u.obs_fields[-1] == "lidar_1079" and u.core.lidar.n_rays == 1080
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape
    obs, *_ = env.step(np.array([0.5, 0.0], dtype=np.float32))
    assert env.observation_space.contains(obs)
    lidar = u.core.lidar
    assert lidar.angles[0] == pytest.approx(math.pi / 2) and lidar.angles[-1] == pytest.approx(-math.pi / 2)
    assert np.all(np.diff(lidar.angles) < 0)  # leftmost first
    # on the oval a car sees the walls on both sides; the 1080-ray scan agrees with mj_ray
    ranges, _ = _ray_by_ray(u.core.world, lidar)
    assert np.array_equal(lidar.ranges, ranges) and (lidar.hits == HIT_WALL).sum() > 500
    assert lidar.reward_rays.size == 9 and lidar.reward_rays[-1] == 1079
    env.close()
    narrow = gym.make("mjrace/TimeTrial-v0", track="oval", lidar={"n_rays": 5, "fov_deg": 90.0})
    ang = narrow.unwrapped.core.lidar.angles
    assert np.allclose(ang, np.radians([45, 22.5, 0, -22.5, -45]))
    assert narrow.observation_space.shape == (len(OBS_FIELDS) + 5,)
    narrow.close()


def test_ray_count_errors() -> None:
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ConfigError, match="n_rays must be a positive integer"):
            LidarConfig(n_rays=bad)
    with pytest.raises(ConfigError, match="fov_deg"):
        LidarConfig(fov_deg=400.0)
    with World(None, ["h2h"]) as w, pytest.raises(ConfigError, match="LidarLayout\\(n_rays=64\\)"):
        Lidar(w, LidarConfig(n_rays=64))
