"""Racing environments: Gymnasium (``mjrace/HeadToHead-v0``, ``mjrace/TimeTrial-v0``), a
PettingZoo ``ParallelEnv`` for self-play, and the shared multi-car core."""

from __future__ import annotations

from typing import Any

__all__ = ["EnvConfig", "RaceEnv", "TimeTrialEnv", "make_config", "parallel_env"]


def __getattr__(name: str) -> Any:
    if name in ("RaceEnv", "TimeTrialEnv"):
        from mjrace.envs import gym_env

        return getattr(gym_env, name)
    if name in ("EnvConfig", "make_config"):
        from mjrace.envs import config

        return getattr(config, name)
    if name == "parallel_env":
        from mjrace.envs.pettingzoo_env import parallel_env

        return parallel_env
    raise AttributeError(f"module 'mjrace.envs' has no attribute {name!r}")
