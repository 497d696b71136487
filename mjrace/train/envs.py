"""The training environment: ``RaceEnv`` with the pool opponent, the curriculum hooks and
per-episode statistics for the logs.

:class:`TrainingEnv` wraps one :class:`~mjrace.envs.gym_env.RaceEnv` (car 0 learns; car 1 is a
:class:`~mjrace.train.opponents.PoolOpponent`), or with ``solo=True`` a one-car
:class:`~mjrace.envs.gym_env.TimeTrialEnv`. Its methods are what the trainer calls in every
worker through ``VecEnv.env_method``: :meth:`set_curriculum`, :meth:`get_curriculum`,
:meth:`set_snapshots`. At the end of an episode ``info["episode_stats"]`` holds the sum of every
reward term, the mean CBF interference, the lap times and the end reason.

The ``info`` of the other steps is empty: the trainer reads only the episode statistics, and
every worker's ``DummyVecEnv`` deep-copies each info and pickles it to the learner at every step
(two dicts of race figures and the reward terms per env: ~15 % of a batched worker's step).
``TrainingEnv(..., full_info=True)`` passes the environment's info through.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from mjrace.envs.gym_env import RaceEnv, TimeTrialEnv
from mjrace.task.reward import TERMS
from mjrace.train.opponents import PoolOpponent


class TrainingEnv(gym.Wrapper):
    """A training environment of a method (see the module docstring)."""

    def __init__(self, method, track: str, t_s: float, solo: bool = False, full_info: bool = False) -> None:
        self.opponent = PoolOpponent(method.pool_config())
        self.solo = solo
        self.full_info = full_info
        env: RaceEnv
        if solo:  # alone on the track (the observation keeps the head-to-head layout)
            env = TimeTrialEnv(config=method.env_config(track=track, t_s=float(t_s), n_cars=1))
        else:
            env = RaceEnv(opponent=self.opponent, config=method.env_config(track=track, t_s=float(t_s)))
        super().__init__(env)
        self.track_name = track
        self._sums = dict.fromkeys(TERMS, 0.0)
        self._interference = 0.0
        self._steps = 0

    @property
    def core(self):
        return self.env.unwrapped.core

    def set_curriculum(self, t_s: float, tire: bool = True, cbf: bool = True) -> float:
        """Set the curriculum t_s of the tire model and/or the CBF lambdas (no recompile)."""
        core = self.core
        if tire:
            core.world.set_tire_scale(float(t_s))
        if cbf:
            for sh in core.shields:
                if sh is not None:
                    sh.set_t_s(float(t_s), tire_t_s=core.world.t_s)
        core.t_s = float(t_s)
        return float(t_s)

    def get_curriculum(self) -> dict[str, float]:
        """The t_s values now in force: the tire's and the shield's (NaN without a shield)."""
        core = self.core
        sh = [s for s in core.shields if s is not None]
        return {"tire": float(core.world.t_s), "cbf": float(sh[0].t_s) if sh else float("nan")}

    def set_snapshots(self, paths: list[str]) -> int:
        """Policy snapshot files for self-play (used from the next episode)."""
        return self.opponent.set_snapshots(paths)

    def reset(self, **kwargs: Any):
        self._sums = dict.fromkeys(TERMS, 0.0)
        self._interference = 0.0
        self._steps = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        for k, v in info.get("reward_terms", {}).items():
            self._sums[k] += v
        self._interference += float(self.core.interference[0])
        self._steps += 1
        if not (terminated or truncated):
            return obs, reward, terminated, truncated, info if self.full_info else {}
        info["episode_stats"] = {
            "terms": dict(self._sums),
            "interference": self._interference / max(1, self._steps),
            "lap_times": list(info.get("lap_times_s", [])),
            "laps": int(info.get("lap", 0)),
            "progress_m": float(info.get("progress_m", 0.0)),
            "end_reason": info.get("end_reason"),
            "opponent": "none" if self.solo else self.opponent.current_name,
            "track": self.track_name,
            "t_s": float(self.core.world.t_s),
            "raceline_lap_s": float(getattr(self.core.raceline, "lap_time", np.nan)),
        }
        if not self.full_info:
            info = {"episode_stats": info["episode_stats"], "end_reason": info.get("end_reason")}
        return obs, reward, terminated, truncated, info
