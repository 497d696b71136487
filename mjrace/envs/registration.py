"""Gymnasium ids of mjrace, registered on ``import mjrace``."""

from __future__ import annotations

import gymnasium as gym

#: id -> (entry point, max_episode_steps or None). The race itself truncates at
#: ``RaceConfig.max_time_s``, so no TimeLimit wrapper is added.
ENV_IDS: dict[str, str] = {
    "mjrace/HeadToHead-v0": "mjrace.envs.gym_env:RaceEnv",
    "mjrace/TimeTrial-v0": "mjrace.envs.gym_env:TimeTrialEnv",
}


def register_all() -> None:
    """Register every id of :data:`ENV_IDS` (idempotent)."""
    for env_id, entry in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry, disable_env_checker=False)
