"""Gymnasium environments: ``mjrace/HeadToHead-v0`` and ``mjrace/TimeTrial-v0``.

Registered when ``mjrace`` is imported::

    import gymnasium as gym
    import mjrace  # noqa: F401  (registers the environments)
    env = gym.make("mjrace/HeadToHead-v0", track="test-0", opponent="pure-pursuit")
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mjrace.agents import make_agent
from mjrace.control.agent import Agent, AgentContext, AgentObservation
from mjrace.task.config import EnvConfig, make_config
from mjrace.task.core import RaceCore, StepResult
from mjrace.task.observation import OBS_FIELDS

OpponentSpec = str | Agent | Callable[[AgentObservation], Any] | None


def make_opponent(opponent: OpponentSpec) -> Agent | Callable[[AgentObservation], Any] | None:
    """An opponent from its spec: an agent name (:func:`~mjrace.agents.make_agent`), an agent
    or callable (as is), or ``None``."""
    if opponent is None:
        return None
    if isinstance(opponent, str):
        return make_agent(opponent)
    return opponent


def agent_context(core: RaceCore, index: int) -> AgentContext:
    """The :class:`AgentContext` of car ``index`` of ``core`` (what an agent's ``reset`` gets)."""
    return AgentContext(
        track=core.track,
        car=core.car,
        index=index,
        raceline=core.raceline,
        control_dt=core.dt,
        n_cars=core.n_cars,
        extras={"core": core},
    )


def agent_observation(core: RaceCore, index: int) -> AgentObservation:
    """What car ``index`` of ``core`` sees now, in the agent interface's form."""
    return AgentObservation(
        states=core.states.copy(),
        index=index,
        time=core.race.time,
        s=np.array([r.progress for r in core.race.records]),
        vector=core.observations[index].copy(),
        lidar=core.lidar.ranges[index].copy(),
    )


def opponent_action(opponent: Agent | Callable[[AgentObservation], Any], ob: AgentObservation) -> np.ndarray:
    """The opponent's ``[throttle, steering]`` for ``ob`` (``act`` of an agent, or the callable)."""
    if hasattr(opponent, "act"):
        return np.asarray(opponent.act(ob), dtype=float)
    return np.asarray(opponent(ob), dtype=float)


def race_info(core: RaceCore, res: StepResult | None) -> dict[str, Any]:
    """The ``info`` of car 0 after a reset (``res`` None) or the step that gave ``res``: its
    race figures, clipped actions, reward terms, the race summary when its race is over, and
    the opponent's figures."""
    info = core.car_info(0)
    info["actions_clipped"] = core.n_clipped
    if res is not None:
        info["reward_terms"] = res.terms[0]
        if res.done[0] or res.truncated[0]:
            info["race"] = core.race.summary()
    if core.n_cars > 1:
        info["opponent"] = core.car_info(1)
    return info


class RaceEnv(gym.Env):
    """Head-to-head racing for one learning car (car 0) against an opponent agent (car 1).

    The paper's low-level environment: a dynamic-bicycle car with Pacejka tires in MuJoCo, on a
    track with walls, against an opponent; the observation holds the car's velocities, its
    Frenet errors to the racing line, the opponent's relative position, the high-level target
    and 32 lidar ranges.

    **Action space** ``Box(-1, 1, (2,))``: ``[throttle d, steering]``; steering is scaled by the
    car's ``delta_max``; ``d < 0`` brakes. Out-of-range actions are clipped and counted in
    ``info["actions_clipped"]``; NaN/inf or a wrong shape raises ``ValueError``.

    **Observation space** ``Box(-clip, clip, (9 + n_rays,))``, float32, see
    :mod:`mjrace.task.core` for the table (``OBS_FIELDS`` then the lidar rays, leftmost first).

    **Rewards**: the sum of the terms of :mod:`mjrace.task.reward` (target checkpoint, time,
    swerve, wall, opponent, brake/slip, CBF constraint, progress, crash, lane rule); each term is in
    ``info["reward_terms"]`` and every weight is a field of ``RewardConfig`` (``reward={...}``).

    **Episode end**: ``terminated`` when the ego car finishes its laps, or goes off track, the
    wrong way, gets stuck, (optionally) hits a wall, or the simulation diverges; ``truncated``
    at ``race.max_time_s``. ``info["end_reason"]`` says which (:class:`~mjrace.sim.race.EndReason`).

    **Arguments**: ``render_mode`` (``"rgb_array"`` or ``None``), ``opponent`` (an agent name
    such as ``"pure-pursuit"``, an :class:`~mjrace.control.agent.Agent`, a callable
    ``f(AgentObservation) -> action``, or ``None`` for a time trial), ``config`` (an
    :class:`~mjrace.task.config.EnvConfig`) and keyword overrides of its fields (``track``,
    ``car``, ``reward={...}``, ``race={...}``, ...).

    **Attributes** as in Gymnasium's MuJoCo environments: ``model``, ``data``, ``dt`` (control
    period), plus ``core`` (the :class:`~mjrace.task.core.RaceCore`), ``track``, ``raceline``.

    **Version history**: v0 — first release.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        render_mode: str | None = None,
        opponent: OpponentSpec = "pure-pursuit",
        config: EnvConfig | None = None,
        **overrides: Any,
    ) -> None:
        self._init_args = (render_mode, opponent, config, overrides)
        n_cars = overrides.pop("n_cars", None)
        if n_cars is None:
            n_cars = 1 if opponent is None else 2
        cfg = make_config(config, n_cars=n_cars, **overrides)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.config = cfg
        self.core = RaceCore(cfg)
        self.core.scored_cars = (0,)  # the opponent's reward is nobody's
        self.model = self.core.model
        self.data = self.core.data
        self.dt = self.core.dt
        self.track = self.core.track
        self.raceline = self.core.raceline
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.dt))}
        clip = cfg.observation.clip
        self.observation_space = spaces.Box(-clip, clip, (self.core.obs_dim,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.obs_fields = OBS_FIELDS + tuple(f"lidar_{k}" for k in range(self.core.n_rays))
        self._opponent = self._make_opponent(opponent) if cfg.n_cars > 1 else None
        self._renderer = None
        self._last_actions = np.zeros((cfg.n_cars, 2))

    # ------------------------------------------------------------------ opponent
    def _make_opponent(self, opponent: OpponentSpec):
        return make_opponent(opponent)

    def _context(self, index: int) -> AgentContext:
        return agent_context(self.core, index)

    def agent_observation(self, index: int) -> AgentObservation:
        """What car ``index`` sees now, in the agent interface's form."""
        return agent_observation(self.core, index)

    def set_opponent(self, opponent: OpponentSpec) -> None:
        """Replace the opponent (takes effect at the next reset)."""
        self._opponent = self._make_opponent(opponent)

    def _opponent_action(self) -> np.ndarray:
        assert self._opponent is not None  # only called when there is an opponent
        return opponent_action(self._opponent, self.agent_observation(1))

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(0, 2**31 - 1))
        poses = None if options is None else options.get("poses")
        obs = self.core.reset(seed=seed, poses=poses)
        if self._opponent is not None and hasattr(self._opponent, "reset"):
            self._opponent.reset(self._context(1), seed=seed + 1)
        self._last_actions[:] = 0.0
        return obs[0], self._info(None)

    def step(self, action):
        a = RaceCore.validate_actions(action, 1)[0]
        actions = np.zeros((self.core.n_cars, 2))
        actions[0] = a
        if self._opponent is not None:
            actions[1] = RaceCore.validate_actions(self._opponent_action(), 1)[0]
        self._last_actions = actions
        res = self.core.step(actions)
        terminated = bool(res.done[0])
        truncated = bool(res.truncated[0]) and not terminated
        info = self._info(res)
        return res.obs[0], float(res.rewards[0]), terminated, truncated, info

    def _info(self, res) -> dict[str, Any]:
        return race_info(self.core, res)

    # ------------------------------------------------------------------ render
    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            from mjrace.render.frames import (
                make_renderer,  # lazy: OpenGL only when frames are asked for
            )

            self._renderer = make_renderer(self.model, self.config.render_height, self.config.render_width)
        from mjrace.render.frames import (
            chase_camera_frame,  # lazy: OpenGL only when frames are asked for
        )

        return chase_camera_frame(self._renderer, self.core.world, car=0)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.core.close()

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict:
        """Pickle as constructor arguments: the copy is a fresh environment (reset it)."""
        render_mode, opponent, _, _ = self._init_args
        return {"args": (render_mode, opponent, self.config)}

    def __setstate__(self, state: dict) -> None:
        render_mode, opponent, config = state["args"]
        RaceEnv.__init__(self, render_mode=render_mode, opponent=opponent, config=config)


class TimeTrialEnv(RaceEnv):
    """One car alone on the track: :class:`RaceEnv` without an opponent (``TimeTrial-v0``).

    The observation keeps the head-to-head layout (the opponent entries read (1, 0): far
    ahead), so a policy trained here runs unchanged in ``HeadToHead-v0``.
    """

    def __init__(self, render_mode: str | None = None, config: EnvConfig | None = None, **overrides: Any):
        overrides.pop("opponent", None)
        super().__init__(render_mode=render_mode, opponent=None, config=config, **overrides)

