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


# ---------------------------------------------------------------------- the ray scene
def _stadium(straight_m: float = 60.0, radius_m: float = 20.0, step_m: float = 1.0):
    """Two exactly straight sides joined by half circles: its straight walls' inner faces are
    planar (MuJoCo refuses the convex hull of a planar mesh piece)."""
    from mjrace.tracks.track import Track

    n_s, n_c = int(straight_m / step_m), int(math.pi * radius_m / step_m)
    pts = [(-straight_m / 2 + i * step_m, -radius_m) for i in range(n_s)]
    pts += [(straight_m / 2 + radius_m * math.cos(a), radius_m * math.sin(a))
            for a in -math.pi / 2 + math.pi * np.arange(n_c) / n_c]  # fmt: skip
    pts += [(straight_m / 2 - i * step_m, radius_m) for i in range(n_s)]
    pts += [(-straight_m / 2 + radius_m * math.cos(a), radius_m * math.sin(a))
            for a in math.pi / 2 + math.pi * np.arange(n_c) / n_c]  # fmt: skip
    return Track(np.array(pts), 3.5, 3.5, name="stadium")


def _hilly():
    from mjrace.tracks.generator import GeneratorConfig, generate_track

    cfg = GeneratorConfig(elevation_amplitude_m=2.0, bank_max_rad=0.1)
    return generate_track(5, "ccw", "moderate", config=cfg, name="hilly-5")


def _random_poses(track, rng: np.random.Generator, car_width: float, n: int) -> list[np.ndarray]:
    """Ego anywhere across the road (a third of them against a wall, some facing it), the
    opponent 1.5-12 m ahead or behind at any heading: every hit class and grazing rays."""
    out = []
    for i in range(n):
        s = rng.uniform(0.0, track.length)
        wl, wr = float(track.width_left(s)), float(track.width_right(s))
        if i % 3 == 0:  # against the left or right wall
            e = (wl if i % 2 else -wr) * rng.uniform(0.93, 1.0) - (1 if i % 2 else -1) * car_width / 2
            head = rng.uniform(-0.5, 0.5)
        else:
            e, head = rng.uniform(-wr, wl) * 0.8, rng.uniform(-math.pi, math.pi) * (i % 3 == 1)
        ds = rng.choice([-1.0, 1.0]) * rng.uniform(1.5, 12.0) if i % 5 else rng.uniform(3.0, 8.0)
        s1 = s + ds
        e1 = rng.uniform(-float(track.width_right(s1)), float(track.width_left(s1))) * 0.8
        out.append(np.array([_pose_on_track(track, s, e, head),
                             _pose_on_track(track, s1, e1, rng.uniform(-math.pi, math.pi))]))  # fmt: skip
    return out


@pytest.mark.parametrize("track_name", ["oval", "test-0", "paper16-cw-steep-0", "hilly", "stadium"])
def test_ray_scene_equals_the_race_model(track_name: str) -> None:
    """Ranges and classes of the ray scene equal the full-model cast exactly (the golden races
    see them), 1080 rays, on shipped, generated (elevation and banking) and straight tracks."""
    from mjrace.vehicle.car_mjcf import LidarLayout

    track = {"hilly": _hilly, "stadium": _stadium}.get(track_name, lambda: get_track(track_name))()
    cfg = LidarConfig(n_rays=1080, range_m=20.0)
    with World(track, ["h2h", "h2h"], lidar=LidarLayout(n_rays=1080)) as w:
        ray, ref = Lidar(w, cfg), Lidar(w, cfg, scene="race")
        assert ray.scene == "ray" and ref.scene == "race" and ref.ray_scene is None
        assert ray.ray_scene is not None
        assert ray.ray_scene.wall_faces == ("all" if track_name == "hilly" else "inner")
        assert ray.ray_scene.model.ngeom < w.model.ngeom / 5
        rng = np.random.default_rng(11)
        counts = np.zeros(3, dtype=int)
        for poses in _random_poses(track, rng, w.cars[0].width, 40):
            w.reset(poses=poses)
            r_ref, h_ref = (a.copy() for a in ref.scan())
            r, h = ray.scan()
            assert np.array_equal(h, h_ref)
            assert np.abs(r - r_ref).max() <= 1e-6
            assert np.array_equal(r, r_ref)  # in fact to the last bit (ray_scene's docstring)
            counts += np.bincount(h.ravel(), minlength=3)
        assert counts.min() > 0  # every hit class was exercised, the opponent included
        # and while driving (the chassis pitches and rolls): a few steps into a wall
        w.reset(poses=[_pose_on_track(track, 5.0, 0.0, 0.4), _pose_on_track(track, 9.0, 0.0)])
        for _ in range(60):
            w.step([[1.0, 0.3], [0.8, -0.2]])
            r_ref, h_ref = (a.copy() for a in ref.scan())
            r, h = ray.scan()
            assert np.array_equal(r, r_ref) and np.array_equal(h, h_ref)


def test_ray_scene_options_and_errors(oval_world) -> None:
    from mjrace.sim.ray_scene import RaySceneConfig

    w = oval_world
    w.reset(poses=[_pose_on_track(w.track, 30.0, 1.0), _pose_on_track(w.track, 36.0, -1.0)])
    ref = Lidar(w, LidarConfig(scene="race")).scan()[0].copy()
    for rs in (RaySceneConfig(wall_faces="all"), RaySceneConfig(wall_piece_length_m=6.0)):
        lidar = Lidar(w, LidarConfig(ray_scene=rs))
        assert np.array_equal(lidar.scan()[0], ref)
    short = Lidar(w, LidarConfig(ray_scene=RaySceneConfig(wall_piece_length_m=6.0))).ray_scene
    assert short is not None and short.n_wall_pieces > len(w.ray_wall_geom_ids)
    with pytest.raises(ConfigError, match="scene"):
        LidarConfig(scene="nope")
    with pytest.raises(ConfigError, match="scene"):
        Lidar(w, scene="nope")
    with pytest.raises(ConfigError, match="wall_faces"):
        RaySceneConfig(wall_faces="outer")
    with pytest.raises(ConfigError, match="wall_piece_length_m"):
        RaySceneConfig(wall_piece_length_m=-1.0)


def test_wall_face_rows_match_the_mesh_layout() -> None:
    """The face layout the ray scene relies on: inner faces use vertex rows 0-1, top 1-2,
    outer 2-3 (vertex 4k + r), and segment k joins breakpoints k and k + 1."""
    from mjrace.tracks.mjcf_config import TrackMjcfConfig
    from mjrace.tracks.mjcf_geometry import wall_face_rows, wall_mesh_pieces, wall_segments

    track, cfg = get_track("oval"), TrackMjcfConfig()
    for side in ("left", "right"):
        s_b, _, _ = wall_segments(track, side, cfg)
        v, f = wall_mesh_pieces(track, s_b, side, cfg)[0]
        surface, segment = wall_face_rows(len(f))
        for face, surf, seg in zip(f, surface, segment):
            assert set(face % 4) <= {surf, surf + 1}
            assert set(face // 4) == {seg, seg + 1}
    with pytest.raises(ValueError, match="6 faces per segment"):
        wall_face_rows(10)


def test_env_observations_do_not_depend_on_the_scene() -> None:
    """Through the user interface: a fixed-seed episode gives the same observations and
    rewards with the ray scene and with the full-model reference."""
    import gymnasium as gym

    import mjrace  # noqa: F401 - registers the envs

    runs = []
    for scene in ("ray", "race"):
        env = gym.make("mjrace/HeadToHead-v0", track="test-0", lidar={"scene": scene},
                       opponent=lambda ob: np.array([0.7, 0.05]))  # fmt: skip
        assert env.unwrapped.core.lidar.scene == scene
        obs, _ = env.reset(seed=4)
        rng = np.random.default_rng(0)
        rows = [obs]
        for _ in range(150):
            obs, rew, term, trunc, _ = env.step(rng.uniform([0.2, -0.4], [1.0, 0.4]).astype(np.float32))
            rows.append(np.append(obs, rew))
            if term or trunc:
                break
        env.close()
        runs.append(rows)
    assert len(runs[0]) == len(runs[1]) > 20
    for a, b in zip(*runs):
        assert np.array_equal(a, b)
