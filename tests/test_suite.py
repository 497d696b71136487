"""The dm_control suite: suite-wide checks (specs, determinism, reward range) on every task, the
dm_control classes (``control.Environment``, ``mujoco.Physics``, ``base.Task``) with their
named accessors, rendering and wrappers, and the same numbers as the Gymnasium environment."""

from __future__ import annotations

import os
import warnings

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from dm_control import mujoco as dm_mujoco  # noqa: E402
from dm_control.rl import control  # noqa: E402
from dm_control.suite import base  # noqa: E402
from dm_control.suite.wrappers import action_scale, pixels  # noqa: E402

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # dm_control.viewer imports glfw, which finds no display
    from dm_control.viewer import runtime  # noqa: E402

import mjrace  # noqa: E402, F401  (registers the Gymnasium ids)
from mjrace import suite  # noqa: E402
from mjrace.errors import ConfigError, UnknownNameError  # noqa: E402
from mjrace.suite.physics import RacePhysics  # noqa: E402
from mjrace.suite.race import HIERARCHICAL_DEFAULTS  # noqa: E402


def _drive(rng: np.random.Generator, wild: bool = False) -> np.ndarray:
    """A throttle-forward action with random steering (``wild``: wide swerves, for the shield)."""
    if wild:
        return np.array([1.0, rng.uniform(-0.8, 0.8)])
    return np.array([0.6 + 0.4 * rng.uniform(-1, 1), 0.3 * rng.uniform(-1, 1)])


@pytest.mark.parametrize("domain,task", suite.ALL_TASKS)
def test_task_specs_determinism_reward_range(domain, task):
    def run(seed):
        env = suite.load(domain, task, task_kwargs={"random": seed},
                         environment_kwargs={"track": "test-0"})
        obs_spec = env.observation_spec()
        rspec = env.reward_spec()
        ts = env.reset()
        assert ts.first()
        trace = []
        rng = np.random.default_rng(0)
        for _ in range(40):
            assert list(ts.observation) == list(obs_spec)
            for name, spec in obs_spec.items():
                v = ts.observation[name]
                spec.validate(v)
                assert np.all(np.isfinite(v)), name
            a = env.action_spec().generate_value() + rng.uniform(-1, 1, 2) * [0.5, 0.2]
            a[0] = abs(a[0]) + 0.3
            ts = env.step(np.clip(a, -1, 1))
            if ts.reward is not None:
                assert rspec.minimum <= ts.reward <= rspec.maximum
                env.discount_spec().validate(np.float64(ts.discount))
            trace.append(np.concatenate([ts.observation[k] for k in obs_spec]))
            if ts.last():
                break
        env.close()
        return np.array(trace)

    a, b = run(7), run(7)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, run(8))


def test_tags_and_unknown_names():
    assert ("race", "head_to_head") in suite.tasks_by_tag("multi_agent")
    assert suite.tasks_by_tag("hierarchical") == (("race", "hierarchical"),)
    with pytest.raises(UnknownNameError, match="time_trial"):
        suite.load("race", "drag_race")
    with pytest.raises(UnknownNameError, match="race"):
        suite.load("rally", "time_trial")


def test_dm_control_classes_and_named_accessors():
    env = suite.load("race", "head_to_head", task_kwargs={"random": 1})
    assert isinstance(env, control.Environment)
    assert isinstance(env.physics, dm_mujoco.Physics)
    assert isinstance(env.task, base.Task)
    world = env.task.core.world
    # one model and one data: the World's, which the tire callback knows
    assert env.physics.model.ptr is world.model and env.physics.data.ptr is world.data
    assert env.physics.timestep() == world.physics_dt
    assert env.control_timestep() == pytest.approx(world.control_dt)
    env.reset()
    for _ in range(25):
        ts = env.step([1.0, 0.0])
    states = world.car_states()
    assert states[0, 3] > 1.0  # the tire forces drive the car: it is moving forward
    for i in range(2):
        qpos = env.physics.named.data.qpos[f"car{i}_free"]
        assert qpos.shape == (7,)
        np.testing.assert_array_equal(qpos[:2], states[i, :2])
    assert env.physics.named.model.body_mass["car0"] > 0
    assert env.physics.car_states().shape == (2, 6)
    assert ts.mid() and ts.discount == 1.0
    with pytest.raises(ValueError, match="shape"):
        env.step([1.0, 0.0, 0.0])
    env.close()


def test_physics_step_is_physics_substeps_with_the_tire_forces():
    envs = [suite.load("race", "time_trial", task_kwargs={"random": 2}) for _ in range(2)]
    for env in envs:
        env.reset()
        env.task.before_step(np.array([1.0, 0.2]), env.physics)
    one, other = (env.physics for env in envs)
    n = one.world.n_substeps
    one.step(n)
    for _ in range(n):
        other.step()  # dm_control's default: one physics step of physics_dt
    assert one.data.time == other.data.time == pytest.approx(n * one.timestep())
    np.testing.assert_array_equal(one.data.qpos, other.data.qpos)
    assert one.car_states()[0, 3] > 0.0  # the callback pushed the car: the World's data
    for env in envs:
        env.close()


def test_physics_needs_a_world():
    with pytest.raises(TypeError, match="World"):
        RacePhysics.from_xml_string("<mujoco/>")


def test_same_numbers_as_the_gym_env():
    env = suite.load("race", "head_to_head", task_kwargs={"random": 7})
    ts = env.reset()
    gym_env = gym.make("mjrace/HeadToHead-v0", opponent="pure-pursuit")
    obs, _ = gym_env.reset(seed=env.task.episode_seed)
    np.testing.assert_array_equal(np.concatenate(list(ts.observation.values())), obs)
    rng = np.random.default_rng(0)
    for _ in range(120):
        a = _drive(rng)
        ts = env.step(a)
        obs, reward, terminated, truncated, info = gym_env.step(a)
        np.testing.assert_array_equal(np.concatenate(list(ts.observation.values())), obs)
        assert ts.reward == reward
        assert ts.last() == (terminated or truncated)
        if ts.last():
            break
    assert env.task.info["progress_m"] == info["progress_m"] > 5.0
    assert env.task.info["reward_terms"] == info["reward_terms"]
    env.close()
    gym_env.close()


def test_hierarchical_planner_targets_and_shield_match_the_gym_env():
    env = suite.load("race", "hierarchical", task_kwargs={"random": 3})
    core = env.task.core
    assert core.config.target.source == "planner" and core.shields[0] is not None
    ts = env.reset()
    gym_env = gym.make("mjrace/HeadToHead-v0", opponent="pure-pursuit", **HIERARCHICAL_DEFAULTS)
    obs, _ = gym_env.reset(seed=env.task.episode_seed)
    gym_core = gym_env.unwrapped.core
    rng = np.random.default_rng(0)
    interference = []
    for _ in range(150):
        a = _drive(rng, wild=True)
        ts = env.step(a)
        obs, reward, terminated, truncated, _ = gym_env.step(a)
        vector = np.concatenate([v for k, v in ts.observation.items() if k != "shield_interference"])
        np.testing.assert_array_equal(vector, obs)
        assert ts.reward == reward
        shield = ts.observation["shield_interference"]
        assert shield[0] == np.float32(gym_core.interference[0])
        assert env.task.info["shield"]["interference"] == pytest.approx(float(shield[0]), rel=1e-6)
        interference.append(float(shield[0]))
        if ts.last():
            break
    assert max(interference) > 0.1  # the shield changed the swerving commands
    # planner targets: on the centerline normal, within the track, speed in the observation
    assert np.all(np.abs(core.target_values[:, 0]) < 10.0) and core.target_values[0, 1] > 0
    env.close()
    gym_env.close()


def test_flat_observation_is_the_paper_vector_and_time_limit_truncates():
    env = suite.load("race", "head_to_head", task_kwargs={"random": 7},
                     environment_kwargs={"flat_observation": True, "time_limit": 0.1})
    spec = env.observation_spec()
    ts = env.reset()
    assert list(ts.observation) == [control.FLAT_OBSERVATION_KEY]
    flat = ts.observation[control.FLAT_OBSERVATION_KEY]
    spec[control.FLAT_OBSERVATION_KEY].validate(flat)
    gym_env = gym.make("mjrace/HeadToHead-v0", opponent="pure-pursuit")
    obs, _ = gym_env.reset(seed=env.task.episode_seed)
    np.testing.assert_array_equal(flat, obs)
    steps = 0
    while not ts.last():
        ts = env.step([0.5, 0.0])
        steps += 1
    assert steps == 5 and ts.discount == 1.0  # 0.1 s of 20 ms steps, a truncation
    assert env.reset().first()
    env.close()
    gym_env.close()


def test_race_time_limit_is_a_truncation_and_race_end_a_termination():
    env = suite.load("race", "time_trial", task_kwargs={"random": 0},
                     environment_kwargs={"race": {"max_time_s": 0.2}})
    env.reset()
    ts = env.step([0.5, 0.0])
    while not ts.last():
        ts = env.step([0.5, 0.0])
    assert ts.discount == 1.0 and env.task.info["end_reason"] == "time_limit"
    env.close()
    env = suite.load("race", "time_trial", task_kwargs={"random": 0})
    env.reset()
    for _ in range(500):  # full throttle, hard left: into the wall, off track or stuck
        ts = env.step([1.0, 1.0])
        if ts.last():
            break
    assert ts.last() and ts.discount == 0.0
    assert env.task.info["end_reason"] not in (None, "time_limit")
    env.close()


def test_environment_kwargs_errors():
    with pytest.raises(ConfigError, match="control_dt"):
        suite.load("race", "time_trial", environment_kwargs={"control_timestep": 0.05})
    with pytest.raises(ConfigError, match="valid"):
        suite.load("race", "time_trial", environment_kwargs={"no_such_option": 1})
    with pytest.raises(ConfigError, match="t_s"):
        suite.load("race", "hierarchical", environment_kwargs={"cbf": {"t_s": 2.0}})


def test_render_pixels_wrapper_and_viewer_runtime():
    env = suite.load("race", "head_to_head", task_kwargs={"random": 0})
    env.reset()
    img = env.physics.render(height=48, width=64, camera_id="car0_chase")
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8 and img.std() > 5.0
    top = env.physics.render(height=48, width=64, camera_id="overhead")
    assert not np.array_equal(img, top)
    # dm_control's own wrappers, unchanged
    wrapped = action_scale.Wrapper(
        pixels.Wrapper(env, pixels_only=False,
                       render_kwargs={"height": 32, "width": 40, "camera_id": "car0_chase"}),
        minimum=np.zeros(2), maximum=np.ones(2),
    )
    spec = wrapped.observation_spec()
    ts = wrapped.reset()
    ts = wrapped.step(np.array([1.0, 0.5]))
    assert ts.mid() and set(spec) == set(ts.observation)
    spec["pixels"].validate(ts.observation["pixels"])
    # what dm_control.viewer.launch(env, policy) runs, without a window
    calls = []

    def policy(time_step):
        calls.append(time_step)
        return np.array([1.0, 0.0])

    rt = runtime.Runtime(env, policy)
    for _ in range(10):
        rt.tick(time_elapsed=0.05, paused=False)
    assert len(calls) >= 10 and rt.last_action is not None
    assert env.task.core.race.time > 0.1
    env.close()
