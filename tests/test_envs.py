"""The Gymnasium, PettingZoo and SB3 faces of the racing environment."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest

import mjrace  # noqa: F401  (registers the environments)
from mjrace.errors import ConfigError
from mjrace.task.observation import OBS_FIELDS
from mjrace.task.reward import TERMS


@pytest.fixture(scope="module")
def h2h():
    env = gym.make("mjrace/HeadToHead-v0", track="test-0")
    yield env
    env.close()


def test_registered_ids_and_spaces(h2h):
    env = h2h.unwrapped
    assert env.observation_space.shape == (len(OBS_FIELDS) + 32,)
    assert env.action_space.shape == (2,)
    assert env.dt == pytest.approx(0.02)
    assert env.model is not None and env.data is not None
    assert len(env.obs_fields) == env.observation_space.shape[0]


def test_gymnasium_check_env():
    from gymnasium.utils.env_checker import check_env

    for env_id in ("mjrace/HeadToHead-v0", "mjrace/TimeTrial-v0"):
        env = gym.make(env_id, track="test-0")
        check_env(env.unwrapped, skip_render_check=True)
        env.close()


def test_sb3_check_env():
    from stable_baselines3.common.env_checker import check_env

    env = gym.make("mjrace/HeadToHead-v0", track="test-0").unwrapped
    check_env(env, warn=True)
    env.close()


def _rollout(env, seed: int, n: int = 60):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    traj = [obs]
    rews = []
    for _ in range(n):
        a = rng.uniform(-1, 1, 2) * np.array([1.0, 0.3])
        a[0] = abs(a[0])
        obs, r, term, trunc, info = env.step(a)
        traj.append(obs)
        rews.append(r)
        if term or trunc:
            break
    return np.array(traj), np.array(rews)


def test_same_seed_same_rollout(h2h):
    o1, r1 = _rollout(h2h, 3)
    o2, r2 = _rollout(h2h, 3)
    assert np.array_equal(o1, o2) and np.array_equal(r1, r2)
    starts = {tuple(h2h.reset(seed=s)[0][5:7].round(3)) for s in range(8)}
    assert len(starts) == 2  # opponent to the left or to the right, both drawn


def test_observation_finite_and_reward_terms(h2h):
    obs, info = h2h.reset(seed=0)
    assert np.all(np.isfinite(obs))
    for _ in range(30):
        obs, r, term, trunc, info = h2h.step(np.array([1.0, 0.0]))
        assert np.all(np.isfinite(obs))
        assert set(info["reward_terms"]) == set(TERMS)
        assert r == pytest.approx(sum(info["reward_terms"].values()))
    assert info["progress_m"] > 1.0  # full throttle moves the car forward
    assert obs[0] > 0.05  # vx observed


@pytest.mark.parametrize("bad", [np.array([np.nan, 0.0]), np.array([0.0, np.inf])])
def test_nan_action_raises(h2h, bad):
    h2h.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        h2h.step(bad)


def test_wrong_shape_raises(h2h):
    h2h.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        h2h.step(np.zeros(3))


def test_out_of_range_actions_are_clipped_and_counted(h2h):
    h2h.reset(seed=0)
    _, _, _, _, info = h2h.step(np.array([3.0, -2.0]))
    assert info["actions_clipped"] == 1
    _, _, _, _, info = h2h.step(np.array([0.5, 0.0]))
    assert info["actions_clipped"] == 1


def test_diverging_simulation_ends_cleanly():
    env = gym.make("mjrace/TimeTrial-v0", track="test-0").unwrapped
    env.reset(seed=0)
    env.data.qvel[:] = np.nan
    obs, r, term, trunc, info = env.step(np.array([0.0, 0.0]))
    assert term and info["end_reason"] == "sim_diverged"
    assert np.all(np.isfinite(obs))
    obs, _ = env.reset(seed=1)
    obs, r, term, _, info = env.step(np.array([0.5, 0.0]))
    assert not term and np.all(np.isfinite(obs))
    env.close()


def test_unknown_override_is_a_clear_error():
    with pytest.raises(ConfigError, match="k_tiem"):
        gym.make("mjrace/TimeTrial-v0", track="test-0", reward={"k_tiem": 1.0})


def test_reward_weights_are_constructor_arguments():
    env = gym.make("mjrace/TimeTrial-v0", track="test-0", reward={"k_progress": 0.0, "k_slip": 0.0,
                                                                  "k_brake": 0.0}).unwrapped
    env.reset(seed=0)
    _, r, _, _, info = env.step(np.array([1.0, 0.0]))
    assert info["reward_terms"]["progress"] == 0.0
    env.close()


def test_pickle_roundtrip(h2h):
    env = pickle.loads(pickle.dumps(h2h.unwrapped))
    o1, _ = env.reset(seed=5)
    o2, _ = h2h.reset(seed=5)
    assert np.array_equal(o1, o2)
    env.close()


def test_opponent_as_callable():
    calls = []

    def opp(ob):
        calls.append(ob.index)
        return np.array([0.3, 0.0])

    env = gym.make("mjrace/HeadToHead-v0", track="test-0", opponent=opp).unwrapped
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.array([0.0, 0.0]))
    assert calls == [1] * 5
    env.close()


def test_dummy_vec_env_16():
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda: gym.make("mjrace/HeadToHead-v0", track="test-0") for _ in range(16)])
    venv.seed(0)
    obs = venv.reset()
    assert obs.shape == (16, len(OBS_FIELDS) + 32)
    for _ in range(10):
        obs, rew, done, info = venv.step(np.tile([1.0, 0.0], (16, 1)))
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rew))
    # every env was seeded differently but all run the same dynamics: speeds are equal
    assert np.allclose(obs[:, 0], obs[0, 0], atol=1e-5)
    venv.close()


def test_subproc_vec_env():
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = SubprocVecEnv([lambda: gym.make("mjrace/HeadToHead-v0", track="test-0") for _ in range(2)],
                         start_method="fork")
    venv.seed(1)
    venv.reset()
    for _ in range(5):
        obs, rew, done, info = venv.step(np.tile([1.0, 0.0], (2, 1)))
    assert obs.shape == (2, len(OBS_FIELDS) + 32) and np.all(np.isfinite(obs))
    venv.close()


@pytest.mark.slow
def test_subproc_vec_env_16():
    from stable_baselines3.common.vec_env import SubprocVecEnv

    # "mjrace:" makes gymnasium import mjrace in the worker (SB3 starts workers with forkserver,
    # which does not import the parent's modules, so a bare id is not registered there)
    venv = SubprocVecEnv([lambda: gym.make("mjrace:mjrace/HeadToHead-v0", track="test-0") for _ in range(16)])
    venv.reset()
    for _ in range(20):
        obs, rew, done, info = venv.step(np.tile([1.0, 0.0], (16, 1)))
    assert np.all(np.isfinite(obs))
    venv.close()


def test_pettingzoo_parallel_api():
    from pettingzoo.test import parallel_api_test

    from mjrace.envs import parallel_env

    env = parallel_env(track="test-0", race={"max_time_s": 4.0})
    parallel_api_test(env, num_cycles=200)
    obs, infos = env.reset(seed=0)
    assert set(obs) == {"car_0", "car_1"}
    obs, rew, term, trunc, infos = env.step({"car_0": [1.0, 0.0], "car_1": [0.5, 0.0]})
    assert infos["car_0"]["progress_m"] > infos["car_1"]["progress_m"] - 1e-6
    env.close()


def test_render_rgb_array():
    env = gym.make("mjrace/HeadToHead-v0", track="test-0", render_mode="rgb_array",
                   render_width=96, render_height=64)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (64, 96, 3) and frame.dtype == np.uint8
    assert frame.std() > 1.0  # not a blank image
    env.close()


def test_pettingzoo_infos_count_illegal_lane_changes():
    """The race record owns the lane-change metric, so the self-play view sees it: car 0 weaves
    across the lanes right behind car 1 on a track whose every segment counts as straight."""
    from mjrace.envs import parallel_env

    env = parallel_env(track="oval", race={"max_time_s": 8.0, "lane_rule_straight_kappa": 10.0,
                                           "random_start_side": False})
    env.reset(seed=0)
    infos = {}
    for k in range(300):
        weave = 0.6 * np.sign(np.sin(2 * np.pi * k / 60.0))
        _, _, term, trunc, infos = env.step({"car_0": [0.5, weave], "car_1": [0.45, 0.0]})
        if any(term.values()) or any(trunc.values()):
            break
    records = env.core.race.records
    assert infos["car_0"]["illegal_lane_changes"] == records[0].illegal_lane_changes
    assert records[0].illegal_lane_changes >= 1
    env.close()


def test_raceline_disk_cache_returns_the_computed_line(tmp_path, monkeypatch) -> None:
    import pickle

    from mjrace import resources
    from mjrace.raceline import compute_raceline
    from mjrace.task import raceline_cache
    from mjrace.task.assets import car, track

    monkeypatch.setenv(resources.CACHE_DIR_ENV, str(tmp_path))
    tr, params = track("test-1"), car("h2h")
    calls = []

    def compute():
        calls.append(1)
        return compute_raceline(tr, car=params)

    first = raceline_cache.cached_raceline(tr, params, None, compute)
    again = raceline_cache.cached_raceline(tr, params, None, compute)
    assert len(calls) == 1  # the second came from disk
    np.testing.assert_array_equal(first.vx, again.vx)
    np.testing.assert_array_equal(first.xy, again.xy)
    assert first.lap_time == again.lap_time
    # another width, car or track is another entry
    keys = {raceline_cache.raceline_key(tr, params, None), raceline_cache.raceline_key(tr, params, 1.2),
            raceline_cache.raceline_key(track("test-2"), params, None),
            raceline_cache.raceline_key(tr, car("formula"), None)}  # fmt: skip
    assert len(keys) == 4
    # a damaged entry is computed again (with a warning) and repaired
    (entry,) = list((tmp_path / "racelines").glob("*.pkl"))
    entry.write_bytes(b"not a pickle")
    with pytest.warns(RuntimeWarning, match="unreadable"):
        repaired = raceline_cache.cached_raceline(tr, params, None, compute)
    assert len(calls) == 2 and repaired.lap_time == first.lap_time
    assert pickle.loads(entry.read_bytes()).lap_time == first.lap_time
    # switched off: always computed
    monkeypatch.setenv(resources.CACHE_SWITCH_ENV, "0")
    raceline_cache.cached_raceline(tr, params, None, compute)
    assert len(calls) == 3


@pytest.mark.parametrize("k_crash", [0.0, 7.5])
def test_crash_term_once_when_a_wall_ends_the_race(k_crash):
    from mjrace.train.config import load_method_config

    env = gym.make("mjrace/TimeTrial-v0", track="test-0", reward={"k_crash": k_crash},
                   race={"end_on_wall_collision": True}).unwrapped  # fmt: skip
    env.reset(seed=0)
    crash = []
    for _ in range(400):  # full throttle, full left lock: into the wall
        _, r, term, trunc, info = env.step(np.array([1.0, 1.0]))
        crash.append(info["reward_terms"]["crash"])
        assert r == pytest.approx(sum(info["reward_terms"].values()))
        if term or trunc:
            break
    assert term and info["end_reason"] == "wall_collision"
    assert crash[-1] == -k_crash and all(c == 0.0 for c in crash[:-1])
    env.close()
    assert load_method_config("ours-crash-penalty").env["reward"]["k_crash"] == 10.0


@pytest.mark.parametrize("k_lane_rule", [0.0, 2.0])
def test_lane_rule_term_charges_each_illegal_lane_change_the_race_counts(k_lane_rule):
    """Weaving across lane boundaries on test-1's straights beside the opponent: the
    ``lane_rule`` term is ``-k_lane_rule`` exactly on the steps whose checkpoint crossing the
    race counts as an illegal lane change, and 0 on every other step."""
    from mjrace.train.config import load_method_config

    env = gym.make("mjrace/HeadToHead-v0", track="test-1", reward={"k_lane_rule": k_lane_rule}).unwrapped
    env.reset(seed=0)
    counted, charged = [], []
    prev = 0
    for t in range(250):
        _, r, term, trunc, info = env.step(np.array([0.7, 0.3 * np.sin(2 * np.pi * t / 40)]))
        counted.append(info["illegal_lane_changes"] > prev)
        prev = info["illegal_lane_changes"]
        charged.append(info["reward_terms"]["lane_rule"])
        assert r == pytest.approx(sum(info["reward_terms"].values()))
        if term or trunc:
            break
    env.close()
    assert sum(counted) >= 2  # the weave breaks the rule more than once
    assert charged == [-k_lane_rule if c else 0.0 for c in counted]
    for m in ("ours", "ours-no-cbf", "thakkar", "e2e", "ours-no-curriculum"):
        assert load_method_config(m).env["reward"]["k_lane_rule"] == 1.0
