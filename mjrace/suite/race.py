"""The ``race`` domain: head-to-head and time-trial tasks as ``dm_env`` environments.

The observation is a dict of named arrays (``velocity`` (3,), ``frenet`` (2,), ``opponent`` (2,),
``target`` (2,), ``lidar`` (n_rays,)), the same normalised quantities as the Gymnasium
observation (:mod:`mjrace.task.core`); the action is ``[throttle, steering]`` in [-1, 1]; the
reward is the paper's (its bounds are in the reward spec); the discount is 0 when the race ends
and 1 otherwise (also at the time limit, which is a truncation).
"""

from __future__ import annotations

import collections
from typing import Any

import dm_env
import numpy as np
from dm_control.utils import containers
from dm_env import specs

from mjrace.envs.gym_env import RaceEnv
from mjrace.task.reward import reward_bounds

SUITE = containers.TaggedTasks()

#: Observation groups: name -> slice of the flat observation vector.
_GROUPS = (("velocity", 0, 3), ("frenet", 3, 5), ("opponent", 5, 7), ("target", 7, 9))


class RaceTask(dm_env.Environment):
    """A ``dm_env`` view of :class:`~mjrace.envs.gym_env.RaceEnv`.

    Args:
        opponent: opponent agent name or object (``None``: time trial).
        random: seed of the episode sequence (an int) or ``None``.
        environment_kwargs: :class:`~mjrace.task.config.EnvConfig` overrides.
    """

    def __init__(self, opponent=None, random: int | None = None, environment_kwargs: dict | None = None):
        self._env = RaceEnv(opponent=opponent, **(environment_kwargs or {}))
        self._rng = np.random.default_rng(random)
        self._reset_next = True
        self.last_info: dict = {}
        core = self._env.core
        self.model, self.data = core.model, core.data
        cfg = core.config
        clip = cfg.observation.clip
        self._obs_spec = collections.OrderedDict(
            (name, specs.BoundedArray((hi - lo,), np.float32, -clip, clip, name=name))
            for name, lo, hi in _GROUPS
        )
        self._obs_spec["lidar"] = specs.BoundedArray((core.n_rays,), np.float32, 0.0, 1.0, name="lidar")
        v_max = float(getattr(core.car, "v_max", 30.0))
        low, high = reward_bounds(
            cfg.reward,
            n_reward_rays=len(core.lidar.reward_rays),
            n_front=int(core.lidar.front_mask.sum()),
            max_step_m=2.0 * v_max * core.dt,
            max_dt_s=cfg.race.max_time_s,
        )
        self._reward_spec = specs.BoundedArray((), np.float64, low, high, name="reward")

    @property
    def gym_env(self):
        """The underlying Gymnasium environment."""
        return self._env

    def _observation(self, flat: np.ndarray) -> collections.OrderedDict:
        obs = collections.OrderedDict(
            (name, flat[lo:hi].astype(np.float32)) for name, lo, hi in _GROUPS
        )
        obs["lidar"] = flat[9:].astype(np.float32)
        return obs

    def reset(self) -> dm_env.TimeStep:
        seed = int(self._rng.integers(0, 2**31 - 1))
        flat, _ = self._env.reset(seed=seed)
        self._reset_next = False
        return dm_env.restart(self._observation(flat))

    def step(self, action) -> dm_env.TimeStep:
        if self._reset_next:
            return self.reset()
        flat, reward, terminated, truncated, info = self._env.step(action)
        self.last_info = info
        obs = self._observation(flat)
        if terminated:
            self._reset_next = True
            return dm_env.termination(reward, obs)
        if truncated:
            self._reset_next = True
            return dm_env.truncation(reward, obs)
        return dm_env.transition(reward, obs)

    def observation_spec(self):
        return self._obs_spec

    def action_spec(self):
        return specs.BoundedArray((2,), np.float64, -1.0, 1.0, name="throttle_steering")

    def reward_spec(self):
        return self._reward_spec

    def discount_spec(self):
        return specs.BoundedArray((), np.float64, 0.0, 1.0, name="discount")

    def close(self) -> None:
        self._env.close()


@SUITE.add("benchmarking", "multi_agent")
def head_to_head(
    random: int | None = None,
    environment_kwargs: dict[str, Any] | None = None,
    opponent: str = "pure-pursuit",
):
    """Race an opponent (a line follower by default) over the configured laps."""
    return RaceTask(opponent=opponent, random=random, environment_kwargs=environment_kwargs)


@SUITE.add("benchmarking", "single_agent")
def time_trial(random: int | None = None, environment_kwargs: dict[str, Any] | None = None):
    """Drive the laps alone, as fast as possible."""
    return RaceTask(opponent=None, random=random, environment_kwargs=environment_kwargs)
