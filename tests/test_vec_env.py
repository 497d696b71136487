"""The batched vector env: the same episodes as DummyVecEnv, attribute and method routing."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from mjrace.errors import ConfigError
from mjrace.train.config import load_method_config
from mjrace.train.vec_env import BatchedSubprocVecEnv, default_workers, split


def test_split_covers_every_env_once_in_order() -> None:
    for n in (1, 2, 5, 16):
        for w in (1, 2, 3, 7):
            parts = split(n, min(w, n))
            assert [i for p in parts for i in p] == list(range(n))
            sizes = [len(p) for p in parts]
            assert max(sizes) - min(sizes) <= 1
    assert 1 <= default_workers(16) <= 16 and default_workers(1) == 1


def _fns(n: int):
    from mjrace.train.trainer import _make_env

    # raceline targets and classical opponents: quick to build, and the episodes end (wall
    # contact, stall) within the steps below, so auto-reset is exercised
    cfg = load_method_config("ours", {"env.target": {"source": "raceline"}, "env.race": {"max_time_s": 1.0}})
    return [_make_env(cfg, "test-0" if i % 2 == 0 else "test-1", 0.5, 10 + i) for i in range(n)]


def _rollout(venv: VecEnv, steps: int) -> list:
    rng = np.random.default_rng(0)
    venv.seed(3)
    out = [venv.reset()]
    for _ in range(steps):
        a = np.column_stack([rng.uniform(0.2, 1.0, venv.num_envs), rng.uniform(-0.4, 0.4, venv.num_envs)])
        obs, rew, done, infos = venv.step(a)
        out.append((obs, rew, done, [(i.get("progress_m"), i.get("end_reason"), "terminal_observation" in i)
                                     for i in infos]))  # fmt: skip
    return out


def test_batched_gives_the_dummy_episodes_and_routes_methods() -> None:
    n, steps = 5, 70  # 70 steps of 20 ms pass the 1 s time limit: every env resets once
    ref = DummyVecEnv(_fns(n))
    got = BatchedSubprocVecEnv(_fns(n), n_workers=2)
    try:
        assert got.n_workers == 2 and got.num_envs == n
        assert got.observation_space == ref.observation_space and got.action_space == ref.action_space
        a, b = _rollout(ref, steps), _rollout(got, steps)
        np.testing.assert_array_equal(a[0], b[0])
        assert any(row[2].any() for row in a[1:])  # episodes did end and reset
        for ra, rb in zip(a[1:], b[1:]):
            np.testing.assert_array_equal(ra[0], rb[0])
            np.testing.assert_array_equal(ra[1], rb[1])
            np.testing.assert_array_equal(ra[2], rb[2])
            assert ra[3] == rb[3]
        # methods and attributes reach the right env, answers in the order asked
        got.env_method("set_curriculum", 0.3, True, True, indices=[4, 1])
        cur = got.env_method("get_curriculum")
        assert [c["tire"] for c in cur] == pytest.approx([0.5, 0.3, 0.5, 0.5, 0.3])
        assert got.get_attr("track_name", indices=[3, 0]) == ["test-1", "test-0"]
        got.set_attr("marker", 7, indices=[2])
        assert got.get_attr("marker", indices=[2]) == [7]
        assert got.has_attr("set_curriculum")
        assert got.env_is_wrapped(DummyVecEnv) == [False] * n
    finally:
        got.close()
        ref.close()
    got.close()  # idempotent


def test_batched_rejects_bad_worker_counts() -> None:
    with pytest.raises(ConfigError, match="n_workers"):
        BatchedSubprocVecEnv(_fns(1), n_workers=0)
    with pytest.raises(ConfigError, match="workers"):
        load_method_config("ours", {"training.workers": -1})
    with pytest.raises(ConfigError, match="vec_env"):
        load_method_config("ours", {"training.vec_env": "threads"})


def test_update_threads_switch_between_collecting_and_updating() -> None:
    import torch

    from mjrace.train.callbacks import UpdateThreadsCallback

    before = torch.get_num_threads()
    cb = UpdateThreadsCallback(2)
    try:
        cb._on_rollout_end()
        assert torch.get_num_threads() == 2  # the update gets the cores
        cb._on_rollout_start()
        assert torch.get_num_threads() == 1  # collecting leaves them to the workers
        assert UpdateThreadsCallback(0).update == 1
    finally:
        torch.set_num_threads(before)
    with pytest.raises(ConfigError, match="update_threads"):
        load_method_config("ours", {"training.update_threads": -2})


def test_training_env_info_is_lean_until_the_episode_ends() -> None:
    from mjrace.train.trainer import _make_env

    env = _fns(1)[0]()
    full = _make_env(load_method_config("ours", {"env.target": {"source": "raceline"},
                                                 "env.race": {"max_time_s": 1.0}}), "test-0", 0.5, 10)()  # fmt: skip
    full.full_info = True
    seen_full = False
    for _ in range(60):
        _, r, term, trunc, info = env.step(np.array([0.6, 0.0]))
        _, r2, *_, info2 = full.step(np.array([0.6, 0.0]))
        assert r == r2  # the same episode either way
        seen_full = seen_full or "reward_terms" in info2
        if term or trunc:
            assert set(info) == {"episode_stats", "end_reason"} and info["episode_stats"]["terms"]
            break
        assert info == {}
    assert (term or trunc) and seen_full
