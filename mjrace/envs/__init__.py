"""Racing environments: Gymnasium (``mjrace/HeadToHead-v0``, ``mjrace/TimeTrial-v0``) and a
PettingZoo ``ParallelEnv`` for self-play, all views on :class:`mjrace.task.core.RaceCore`.

``EnvConfig``, ``make_config`` and ``RaceCore`` are re-exported from :mod:`mjrace.task` (where the
race core, its configuration, observation and reward live). The heavy modules load lazily, on
first use of a name (start-up time: ``import mjrace`` registers the environments without
importing MuJoCo, torch or gymnasium's env machinery).
"""

from __future__ import annotations

from typing import Any

__all__ = ["EnvConfig", "RaceCore", "RaceEnv", "TimeTrialEnv", "make_config", "parallel_env"]


def __getattr__(name: str) -> Any:
    # in-function imports: start-up time (see the module docstring)
    if name in ("RaceEnv", "TimeTrialEnv"):
        from mjrace.envs import gym_env

        return getattr(gym_env, name)
    if name in ("EnvConfig", "make_config"):
        from mjrace.task import config

        return getattr(config, name)
    if name == "RaceCore":
        from mjrace.task.core import RaceCore

        return RaceCore
    if name == "parallel_env":
        from mjrace.envs.pettingzoo_env import parallel_env

        return parallel_env
    raise AttributeError(f"module 'mjrace.envs' has no attribute {name!r}")
