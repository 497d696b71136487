"""PettingZoo ``ParallelEnv``: every car is an agent (``car_0``, ``car_1``, ...), for self-play.

Each agent has the observation, action and reward of the single-agent environment
(:class:`~mjrace.envs.gym_env.RaceEnv`), computed for its own car by the shared
:class:`~mjrace.task.core.RaceCore`. An agent leaves ``agents`` when its race ends.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from mjrace.task.config import EnvConfig, make_config
from mjrace.task.core import RaceCore


class RaceParallelEnv(ParallelEnv):
    """Head-to-head race with all cars controlled by the caller."""

    metadata = {"render_modes": ["rgb_array"], "name": "mjrace_head_to_head_v0", "is_parallelizable": True}

    def __init__(self, render_mode: str | None = None, config: EnvConfig | None = None, **overrides: Any):
        overrides.setdefault("n_cars", 2)
        self.config = make_config(config, **overrides)
        self.render_mode = render_mode
        self.core = RaceCore(self.config)
        self.possible_agents = [f"car_{i}" for i in range(self.core.n_cars)]
        self.agents: list[str] = []
        clip = self.config.observation.clip
        self._obs_space = spaces.Box(-clip, clip, (self.core.obs_dim,), dtype=np.float32)
        self._act_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self._renderer = None

    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Box:
        return self._act_space

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is None:
            seed = int(cast(int, np.random.SeedSequence().entropy) % (2**31 - 1))
        poses = None if options is None else options.get("poses")
        obs = self.core.reset(seed=seed, poses=poses)
        self.agents = list(self.possible_agents)
        observations = {a: obs[i] for i, a in enumerate(self.possible_agents)}
        infos = {a: self.core.car_info(i) for i, a in enumerate(self.possible_agents)}
        return observations, infos

    def step(self, actions: dict[str, Any]):
        unknown = set(actions) - set(self.possible_agents)
        if unknown:
            raise ValueError(f"unknown agents {sorted(unknown)}; agents are {self.possible_agents}")
        a = np.zeros((self.core.n_cars, 2))
        for i, name in enumerate(self.possible_agents):
            if name in actions and name in self.agents:
                a[i] = RaceCore.validate_actions(actions[name], 1)[0]
        res = self.core.step(a)
        live = list(self.agents)
        obs, rew, term, trunc, infos = {}, {}, {}, {}, {}
        for i, name in enumerate(self.possible_agents):
            if name not in live:
                continue
            obs[name] = res.obs[i]
            rew[name] = float(res.rewards[i])
            term[name] = bool(res.done[i])
            trunc[name] = bool(res.truncated[i]) and not term[name]
            info = self.core.car_info(i)
            info["reward_terms"] = res.terms[i]
            infos[name] = info
        self.agents = [a_ for a_ in live if not (term[a_] or trunc[a_])]
        return obs, rew, term, trunc, infos

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from mjrace.render.frames import (  # lazy: OpenGL only when frames are asked for
            chase_camera_frame,
            make_renderer,
        )

        if self._renderer is None:
            self._renderer = make_renderer(self.core.model, self.config.render_height, self.config.render_width)
        return chase_camera_frame(self._renderer, self.core.world, car=0)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.core.close()


def parallel_env(**kwargs: Any) -> RaceParallelEnv:
    """The PettingZoo parallel environment (keyword arguments as :class:`RaceParallelEnv`)."""
    return RaceParallelEnv(**kwargs)
