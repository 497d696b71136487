"""The World API: build, reset, step, states, callback dispatch, lifetime, determinism."""

from __future__ import annotations

import gc
import math

import mujoco
import numpy as np
import pytest

from mjrace import World
from mjrace.errors import ConfigError
from mjrace.vehicle import callback as cb
from mjrace.vehicle import load_car
from mjrace.vehicle.car_mjcf import LidarLayout


@pytest.fixture()
def world():
    w = World(None, ["h2h", "h2h"])
    yield w
    w.close()


def _drive(w: World, n: int, acts) -> np.ndarray:
    out = []
    for _ in range(n):
        w.step(acts)
        out.append(w.car_states())
    return np.array(out)


def test_attributes_and_mass_properties() -> None:
    w = World(None, ["h2h", "orca", "formula"])
    try:
        assert w.n_cars == 3 and w.control_dt == 0.02
        # mixed cars: the smallest default step of the study (orca) that divides control_dt
        assert w.physics_dt == pytest.approx(min(p.physics_dt for p in w.cars))
        assert w.n_substeps * w.physics_dt == pytest.approx(w.control_dt)
        assert w.model.opt.timestep == pytest.approx(w.physics_dt)
        for i, p in enumerate(w.cars):
            body = w.car_body_ids[i]
            subtree = w.model.body_subtreemass[body]
            assert subtree == pytest.approx(p.m, rel=1e-12)
            assert w.model.body_inertia[body][2] == pytest.approx(p.I_z, rel=1e-12)
            assert np.allclose(w.model.body_ipos[body], 0.0)
        assert w.lidar_site_ids.shape == (3, 32)
        assert w.chassis_geom_ids.shape == (3,) and w.car_body_ids.shape == (3,)
        assert w.wall_geom_ids.size == 0 and w.ray_wall_geom_ids.size == 0
        for name in ("car0_chase", "car0_onboard", "car2_chase"):
            assert mujoco.mj_name2id(w.model, mujoco.mjtObj.mjOBJ_CAMERA, name) >= 0
    finally:
        w.close()


def test_lidar_fan_left_to_right_and_configurable() -> None:
    w = World(None, ["h2h"], lidar=LidarLayout(n_rays=9))
    try:
        assert w.lidar_site_ids.shape == (1, 9)
        w.reset(poses=[[0.0, 0.0, 0.5, 0.0]])
        mats = w.data.site_xmat[w.lidar_site_ids[0]].reshape(-1, 3, 3)
        dirs = mats[:, :, 2]  # site z axis = ray direction
        yaw = 0.5
        left = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
        assert np.allclose(dirs[0], left, atol=1e-9)
        assert np.allclose(dirs[-1], -left, atol=1e-9)
        assert np.allclose(dirs[4], [math.cos(yaw), math.sin(yaw), 0.0], atol=1e-9)
        angles = np.arctan2(dirs[:, 1], dirs[:, 0]) - yaw
        assert np.all(np.diff(angles) < 0)  # strictly from left to right
    finally:
        w.close()
    with pytest.raises(ValueError, match="n_rays"):
        LidarLayout(n_rays=0)


def test_reset_poses_and_states(world) -> None:
    s = world.reset(poses=[[1.0, 2.0, 0.7, 5.0], [-3.0, 0.5, -2.0, 0.0]])
    assert s.shape == (2, 6)
    assert np.allclose(s[:, :3], [[1.0, 2.0, 0.7], [-3.0, 0.5, -2.0]])
    assert np.allclose(s[:, 3:], [[5.0, 0, 0], [0, 0, 0]], atol=1e-12)
    assert world.time == 0.0
    world.step([[0.0, 0.0], [0.0, 0.0]])
    assert world.time == pytest.approx(world.control_dt)
    with pytest.raises(ValueError, match=r"\(2, 4\)"):
        world.reset(poses=[[0, 0, 0, 0]])
    with pytest.raises(ValueError, match="finite"):
        world.reset(poses=[[0, 0, np.nan, 0], [0, 0, 0, 0]])


def test_step_validates_and_clips(world) -> None:
    with pytest.raises(ValueError, match=r"\(2, 2\)"):
        world.step(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="finite"):
        world.step([[np.nan, 0.0], [0.0, 0.0]])
    world.step([[3.0, -7.0], [0.5, 0.25]])
    assert np.array_equal(world.last_actions, [[1.0, -1.0], [0.5, 0.25]])
    assert world.slip_angles().shape == (2, 2)


def test_throttle_steer_and_reverse_no_nan(world) -> None:
    world.reset()
    traj = _drive(world, 100, [[1.0, 0.5], [1.0, -0.5]])
    assert np.isfinite(traj).all() and not world.diverged
    assert traj[-1, 0, 3] > 5 and traj[-1, 0, 5] > 0 and traj[-1, 1, 5] < 0  # left / right turns
    back = _drive(world, 150, [[-1.0, 0.2], [-1.0, 0.2]])
    assert np.isfinite(back).all() and (back[-1, :, 3] < 0).all()  # braked and reversing
    # vertical support holds the car at its centre-of-mass height, nothing horizontal from it
    z = world.data.qpos[world._qadr + 2]
    assert np.allclose(z, world.cars[0].cg_height, atol=0.01)


def test_wheels_spin_and_front_wheels_steer(world) -> None:
    world.reset(poses=[[0, 0, 0, 5.0], [0, -2, 0, 0.0]])
    q0 = world.model.geom_quat[world.wheel_geom_ids].copy()
    world.step([[0.0, 1.0], [0.0, 0.0]])
    # the step only integrates the spin; the quaternions are written when something renders
    assert np.array_equal(world.model.geom_quat[world.wheel_geom_ids], q0)
    world.sync_visuals()
    q1 = world.model.geom_quat[world.wheel_geom_ids]
    assert not np.allclose(q0[0], q1[0])  # moving car's wheels turned
    assert np.allclose(q0[1], q1[1])  # the car at rest: wheels still
    assert not np.allclose(q1[0, 0], q1[0, 2])  # front wheel steered, rear not


def test_determinism_bitwise() -> None:
    rng = np.random.default_rng(3)
    acts = rng.uniform(-1, 1, size=(60, 2, 2))
    runs = []
    for _ in range(2):
        with World(None, ["h2h", "h2h"]) as w:
            w.reset(seed=7, poses=[[0, 0, 0, 4.0], [0, -2, 0.1, 6.0]])
            runs.append(np.array([(w.step(a), w.car_states())[1] for a in acts]))
    assert np.array_equal(runs[0], runs[1])


def test_sixteen_worlds_interleaved_equal_alone() -> None:
    rng = np.random.default_rng(11)
    n_worlds, n_steps = 16, 25
    acts = rng.uniform(-1, 1, size=(n_worlds, n_steps, 2, 2))
    poses = [[[0, 0, 0, 3.0 + k], [0, -2, 0.2, 1.0 * k]] for k in range(n_worlds)]
    worlds = [World(None, ["h2h", "h2h"]) for _ in range(n_worlds)]
    for w, p in zip(worlds, poses):
        w.reset(poses=p)
    inter = np.zeros((n_worlds, n_steps, 2, 6))
    for t in range(n_steps):
        for k, w in enumerate(worlds):
            w.step(acts[k, t])
            inter[k, t] = w.car_states()
    for w in worlds:
        w.close()
    for k in (0, 7, 15):
        with World(None, ["h2h", "h2h"]) as w:
            w.reset(poses=poses[k])
            alone = np.array([(w.step(a), w.car_states())[1] for a in acts[k]])
        assert np.array_equal(alone, inter[k]), k


def test_many_worlds_made_and_dropped_do_not_leak() -> None:
    gc.collect()
    base = cb.registered_count()
    for _ in range(50):
        w = World(None, ["h2h"])
        w.step([[1.0, 0.0]])
        del w
    gc.collect()
    assert cb.registered_count() == base
    keep = World(None, ["h2h"])
    assert cb.registered_count() == base + 1
    keep.close()
    assert cb.registered_count() == base and keep.closed


def test_closed_world_gets_no_forces_and_no_stale_dispatch() -> None:
    w = World(None, ["h2h"])
    w.reset(poses=[[0, 0, 0, 2.0]])
    w.close()
    for _ in range(20):
        w.step([[1.0, 0.0]])
    assert w.car_states()[0, 3] == pytest.approx(2.0, abs=1e-6)  # coasting: no tire forces
    live = World(None, ["h2h"])  # a new world (maybe at a reused address) gets its own forces
    live.reset(poses=[[0, 0, 0, 2.0]])
    live.step([[1.0, 0.0]])
    assert live.car_states()[0, 3] > 2.1
    live.close()


_COMPILE_WHILE_PYTHON_DISPATCHER = """
import mujoco
from mjrace import World
from mjrace.mjutil import compile_spec
from mjrace.sim.world import WorldOptions
from mjrace.vehicle import callback as cb

with World(None, ["h2h"], options=WorldOptions(tire_backend="python")):
    assert mujoco.get_mjcb_control() is cb.dispatcher() is cb._dispatch
    spec = mujoco.MjSpec.from_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
    try:
        spec.compile()
    except Exception:
        print("plain compile refused")
    model = compile_spec(spec)
    assert model.ngeom == 1 and mujoco.get_mjcb_control() is cb.dispatcher() is not None
    other = mujoco.MjData(model)
    mujoco.mj_step(model, other)  # unregistered data: the dispatcher leaves it alone
print("compiled", model.ngeom, mujoco.get_mjcb_control() is None)
"""


def test_callback_cleared_around_compiles() -> None:
    # The Python dispatcher: MuJoCo cannot compile while it is set (the native one it can).
    # The callback is process-global and a native world kept alive by another test's fixture
    # in this worker would make the native dispatcher the installed one, so a fresh process.
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _COMPILE_WHILE_PYTHON_DISPATCHER],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines() == ["plain compile refused", "compiled 1 True"]


def test_tire_scale_changes_without_recompile(world) -> None:
    model = world.model
    finals = {}
    for t in (1.0, 0.0):
        world.set_tire_scale(t)
        assert world.t_s == t
        world.reset(poses=[[0, 0, 0, 12.0], [0, -3, 0, 12.0]])
        traj = _drive(world, 40, [[0.3, 1.0], [0.3, 1.0]])
        finals[t] = traj[-1, 0]
    assert world.model is model
    assert not np.allclose(finals[1.0], finals[0.0])
    with pytest.raises(ValueError, match="t_s"):
        world.set_tire_scale(1.5)


def test_divergence_is_flagged_not_raised(world, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warnings to ./MUJOCO_LOG.TXT
    world.reset()
    world.data.qvel[0] = np.inf
    world.step([[0.0, 0.0], [0.0, 0.0]])
    assert world.diverged and world.diverge_reason
    world.step([[0.0, 0.0], [0.0, 0.0]])  # stays flagged, no exception
    world.reset()
    assert not world.diverged and world.diverge_reason == ""
    world.step([[0.5, 0.0], [0.5, 0.0]])
    assert not world.diverged


def test_bad_steps_and_cars() -> None:
    with pytest.raises(ConfigError, match="divide"):
        World(None, ["h2h"], physics_dt=0.003)
    with pytest.raises(ConfigError, match="at least one"):
        World(None, [])
    from mjrace.errors import UnknownNameError

    with pytest.raises(UnknownNameError):
        World(None, ["nope"])


def test_car_params_objects_accepted() -> None:
    p = load_car("orca")
    with World(None, [p], physics_dt=0.001) as w:
        assert w.cars[0] is p and w.n_substeps == 20


def test_world_on_track_has_walls_and_cars_on_road() -> None:
    from mjrace.tracks.registry import get_track

    track = get_track("oval")
    with World(track, ["h2h", "h2h"]) as w:
        m = w.model
        assert w.wall_geom_ids.size > 10
        names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in w.wall_geom_ids}
        assert all(n.startswith(("wall_left_", "wall_right_")) for n in names)
        ray_names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in w.ray_wall_geom_ids]
        assert len(ray_names) >= 4 and all(n.startswith(("wall_left_visual_", "wall_right_visual_")) for n in ray_names)
        assert {n.split("_")[1] for n in ray_names} == {"left", "right"}
        s = w.reset()
        s_track, e = track.to_frenet(s[:, :2])
        assert e[0] > 0 > e[1]  # car 0 left of the centreline, car 1 right
        traj = _drive(w, 50, [[0.5, 0.0], [0.5, 0.0]])
        assert np.isfinite(traj).all() and not w.diverged and traj[-1, 0, 3] > 5


def test_callback_uninstalled_when_last_world_closes() -> None:
    import gc

    gc.collect()
    before = cb.registered_count()  # worlds other tests of this process still hold
    w = World(None, ["h2h"])
    assert mujoco.get_mjcb_control() is cb.dispatcher() is not None
    assert cb.registered_count() == before + 1
    w.close()
    assert cb.registered_count() == before
    if before == 0:
        assert mujoco.get_mjcb_control() is None
        # plain compiles work again with no world alive
        spec = mujoco.MjSpec.from_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
        assert spec.compile().ngeom == 1


def test_slip_angles_match_the_reference_model_forward_and_reverse(world) -> None:
    from mjrace.vehicle.dynamics import slip_angles

    for vx in (4.0, 0.05, -3.0):
        world.reset(poses=[[0.0, 0.0, 0.3, vx], [0.0, 3.0, -0.2, vx]])
        world.step([[0.2, 0.6], [-0.4, -0.3]])
        states = world.car_states()
        got = world.slip_angles()
        assert np.array_equal(got, world.slip_angles(states))
        for i, p in enumerate(world.cars):
            delta = world.last_actions[i, 1] * p.delta_max
            assert np.allclose(got[i], slip_angles(states[i], delta, p), atol=1e-12)


def test_speed_limiter_holds_in_mujoco(world) -> None:
    """Full throttle on the flat: the MuJoCo car stops accelerating at the car's v_limit."""
    world.reset()
    traj = _drive(world, 1200, [[1.0, 0.0], [1.0, 0.0]])  # 6 s: eq. 2 alone would reach ~50 m/s
    p = world.cars[0]
    assert np.isfinite(traj).all() and not world.diverged
    assert (traj[-1, :, 3] > p.v_max).all() and (traj[:, :, 3] <= p.v_limit + 0.05).all()


def test_a_wall_bounce_inside_one_control_step_counts(tmp_path) -> None:
    """Contacts are kept from every physics step of a control step, not only from its final
    state: an h2h car at 20 m/s grazing the wall of gen-cw-steep-2043 (the state recorded one
    control step before, from an lqr lap) touches it in the middle physics steps and is clear of
    it at the end. The race counts the contact; stepping one physics step at a time is what
    ``mj_step(nstep=n)`` does, bit for bit."""
    import gymnasium as gym

    from mjrace.tracks import generate_track, write_tum

    path = tmp_path / "gen-cw-steep-2043.csv"
    write_tum(generate_track(2043, "cw", "steep", name="gen-cw-steep-2043"), path)
    env = gym.make("mjrace/TimeTrial-v0", track=str(path)).unwrapped
    env.reset(seed=0)
    core = env.core
    m, d = core.world.model, core.world.data
    qpos = [36.03611561963758, 21.944064396275845, 0.09989224457978382, -0.8335138189610155, 0.0, 0.0,
            0.5524986095919353]
    qvel = [11.087737553513014, -16.77531212770182, 0.0, 0.0, 0.0, -0.9459943326464528]
    d.qpos[:7], d.qvel[:6] = qpos, qvel  # the chassis free joint comes first
    d.time = 12.32
    mujoco.mj_forward(m, d)
    ref = mujoco.MjData(m)  # the same step in one call, for the bitwise check
    ref.qpos[:], ref.qvel[:], ref.time = d.qpos, d.qvel, d.time
    u = np.array([[0.41134997683389163, -0.07449790735902816]])
    core.world.set_inputs(u)
    ref.ctrl[:] = d.ctrl
    core.world.attach(ref)
    core.world.advance()
    mujoco.mj_step(m, ref, nstep=core.world.n_substeps)
    assert np.array_equal(d.qpos, ref.qpos) and np.array_equal(d.qvel, ref.qvel)
    walls = set(core.world.wall_geom_ids.tolist())
    final = [p for p in d.contact.geom[: d.ncon].tolist() if walls & set(p)]
    during = [p for p in core.world.step_contacts if walls & set(p)]
    assert final == [] and during  # in contact during the step, clear of the wall at its end
    wall, _ = core._contacts()
    assert wall[0]
    env.close()
