"""The ``race`` domain: head-to-head, time-trial and hierarchical tasks, the dm_control way.

Each task function returns a :class:`RaceEnvironment` (a ``dm_control.rl.control.Environment``)
over a :class:`~mjrace.suite.physics.RacePhysics` (a ``dm_control.mujoco.Physics`` sharing the
race World's model and data) and a :class:`RaceTask` (a ``dm_control.suite.base.Task``), so
``physics.named.data.qpos["car0_free"]``, ``physics.render(camera_id="car0_chase")``,
``dm_control.viewer.launch(env, policy=...)`` and dm_control's wrappers work unchanged.

The task drives :class:`~mjrace.task.core.RaceCore`'s two halves around the physics step:
``before_step`` (the opponent's action, the shield, the cars' inputs) and ``after_step`` (race
bookkeeping, lidar, rewards, observations), so observations and rewards are the Gymnasium
environment's (:class:`~mjrace.envs.gym_env.RaceEnv`) at the same seed and actions.

The observation is an ``OrderedDict`` of float32 arrays: ``velocity`` (3,), ``frenet`` (2,),
``opponent`` (2,), ``target`` (2,), ``lidar`` (n_rays,), in this order the paper's vector
(``flat_observation=True`` gives exactly it); the ``hierarchical`` task adds
``shield_interference`` (1,). The action is ``[throttle, steering]`` in [-1, 1]; the reward is
the paper's (its bounds are in the reward spec); the discount is 0 when the race ends and 1
otherwise (also at the race's time limit, a truncation: a ``LAST`` step with discount 1).
"""

from __future__ import annotations

import collections
import math
from typing import Any

import numpy as np
from dm_control.rl import control
from dm_control.suite import base
from dm_control.utils import containers
from dm_env import specs

from mjrace.envs.gym_env import (
    OpponentSpec,
    agent_context,
    agent_observation,
    make_opponent,
    opponent_action,
    race_info,
)
from mjrace.errors import ConfigError
from mjrace.suite.physics import RacePhysics
from mjrace.task.config import make_config
from mjrace.task.core import RaceCore, StepResult
from mjrace.task.reward import reward_bounds

SUITE = containers.TaggedTasks()

#: Observation groups: name -> slice of the flat observation vector (the lidar follows).
_GROUPS = (("velocity", 0, 3), ("frenet", 3, 5), ("opponent", 5, 7), ("target", 7, 9))

#: ``environment_kwargs`` keys that are ``control.Environment`` arguments (the rest configure
#: the race: :class:`~mjrace.task.config.EnvConfig` fields).
ENVIRONMENT_ARGS = ("time_limit", "flat_observation")

#: The ``hierarchical`` task's configuration under the user's ``environment_kwargs``: planner
#: targets, and the shield on car 0 at full strength (its curriculum ``t_s`` 0: the lambdas of
#: eq. 6 at ``lambda_i0``; at the default ``t_s`` 1 it would never interfere) over the real tire.
HIERARCHICAL_DEFAULTS: dict[str, Any] = {
    "target": {"source": "planner"},
    "cbf": {"enabled": True, "cars": "ego", "t_s": 0.0},
}

#: The largest shield interference ``|u - u_ref|``: the diagonal of the action box [-1, 1]^2.
MAX_INTERFERENCE = 2.0 * math.sqrt(2.0)


class RaceTask(base.Task):
    """Car 0 of a :class:`~mjrace.task.core.RaceCore` learns; car 1 is an opponent agent.

    Args:
        core: the race (its :class:`~mjrace.task.config.EnvConfig` sets track, targets, shield).
        opponent: agent name, :class:`~mjrace.control.agent.Agent`, callable
            ``f(AgentObservation) -> action`` or ``None`` (no opponent).
        random: seed (int), ``numpy.random.RandomState`` or ``None``; each episode draws its
            race seed (:attr:`episode_seed`) from it.
        shield_observation: add ``shield_interference`` (car 0's ``|u - u_ref|``) to the
            observation.
    """

    def __init__(
        self,
        core: RaceCore,
        opponent: OpponentSpec = None,
        random: int | np.random.RandomState | None = None,
        shield_observation: bool = False,
    ) -> None:
        super().__init__(random=random)
        self.core = core
        self.opponent = make_opponent(opponent) if core.n_cars > 1 else None
        self.shield_observation = shield_observation
        #: The race seed of the current episode (``RaceEnv.reset(seed=...)`` gives the same race).
        self.episode_seed: int | None = None
        self._result: StepResult | None = None
        self._actions = np.zeros((core.n_cars, 2))
        cfg = core.config
        clip = cfg.observation.clip
        obs_spec = collections.OrderedDict(
            (name, specs.BoundedArray((hi - lo,), np.float32, -clip, clip, name=name))
            for name, lo, hi in _GROUPS
        )
        obs_spec["lidar"] = specs.BoundedArray((core.n_rays,), np.float32, 0.0, 1.0, name="lidar")
        if shield_observation:
            obs_spec["shield_interference"] = specs.BoundedArray(
                (1,), np.float32, 0.0, MAX_INTERFERENCE, name="shield_interference"
            )
        self._obs_spec = obs_spec
        v_max = float(getattr(core.car, "v_max", 30.0))
        low, high = reward_bounds(
            cfg.reward,
            n_reward_rays=len(core.lidar.reward_rays),
            n_front=int(core.lidar.front_mask.sum()),
            max_step_m=2.0 * v_max * core.dt,
            max_dt_s=cfg.race.max_time_s,
        )
        self._reward_spec = specs.BoundedArray((), np.float64, low, high, name="reward")

    # ------------------------------------------------------------------ episode
    def initialize_episode(self, physics: RacePhysics) -> None:
        """A new race: the grid start, the lidar and the targets, from a seed of ``random``.

        ``base.Task.initialize_episode`` is not called: it only resets the reward colours of
        dm_control's own models (through ``after_step``, which here is the race update)."""
        seed = int(self.random.randint(0, 2**31 - 1))
        self.episode_seed = seed
        self.core.reset(seed=seed)
        if self.opponent is not None and hasattr(self.opponent, "reset"):
            self.opponent.reset(agent_context(self.core, 1), seed=seed + 1)
        self._actions[:] = 0.0
        self._result = None

    def before_step(self, action, physics: RacePhysics) -> None:
        """Car 0's ``action`` and the opponent's, through the shield into the cars' inputs."""
        core = self.core
        actions = self._actions
        actions[:] = 0.0
        actions[0] = RaceCore.validate_actions(action, 1)[0]
        if self.opponent is not None:
            actions[1] = RaceCore.validate_actions(
                opponent_action(self.opponent, agent_observation(core, 1)), 1
            )[0]
        core.before_step(actions)

    def after_step(self, physics: RacePhysics) -> None:
        """The race update after the physics step: laps, collisions, lidar, rewards."""
        self._result = self.core.after_step()

    # ------------------------------------------------------------------ readings
    def get_observation(self, physics: RacePhysics) -> collections.OrderedDict:
        flat = self.core.observations[0]
        obs = collections.OrderedDict((name, flat[lo:hi].copy()) for name, lo, hi in _GROUPS)
        obs["lidar"] = flat[9:].copy()
        if self.shield_observation:
            obs["shield_interference"] = np.array([self.core.interference[0]], dtype=np.float32)
        return obs

    def get_reward(self, physics: RacePhysics) -> float:
        return 0.0 if self._result is None else float(self._result.rewards[0])

    def get_termination(self, physics: RacePhysics) -> float | None:
        """0 when car 0's race is over, 1 at the race's time limit (a truncation), else None."""
        res = self._result
        if res is None:
            return None
        if res.done[0]:
            return 0.0
        if res.truncated[0]:
            return 1.0
        return None

    @property
    def info(self) -> dict[str, Any]:
        """The Gymnasium environment's ``info`` of the last step (race figures, reward terms,
        the race summary at the end, the opponent's figures), plus ``shield`` (car 0's last
        shield report, with ``interference`` ``|u - u_ref|``) when car 0 is shielded."""
        info = race_info(self.core, self._result)
        shield = self.core.shields[0]
        if shield is not None:
            info["shield"] = {
                **getattr(shield, "last_info", {}),
                "interference": float(self.core.interference[0]),
                "violation_sq": float(self.core.violation_sq[0]),
            }
        return info

    # ------------------------------------------------------------------ specs
    def action_spec(self, physics: RacePhysics) -> specs.BoundedArray:
        return specs.BoundedArray((2,), np.float64, -1.0, 1.0, name="throttle_steering")

    def observation_spec(self, physics: RacePhysics) -> collections.OrderedDict:
        return self._obs_spec

    def reward_spec(self) -> specs.BoundedArray:
        """The per-step reward's bounds (:func:`~mjrace.task.reward.reward_bounds`)."""
        return self._reward_spec


class RaceEnvironment(control.Environment):
    """``control.Environment`` of a :class:`RaceTask`, with the task's reward spec, the discount
    spec, a flat observation spec when ``flat_observation`` is set, and :meth:`close`."""

    _task: RaceTask
    _physics: RacePhysics

    def reward_spec(self) -> specs.BoundedArray:
        return self._task.reward_spec()

    def discount_spec(self) -> specs.BoundedArray:
        return specs.BoundedArray((), np.float64, 0.0, 1.0, name="discount")

    def observation_spec(self) -> collections.OrderedDict:
        spec = self._task.observation_spec(self._physics)
        if not self._flat_observation:
            return spec
        # control.Environment flattens observations but not a task's own spec.
        low = np.concatenate([np.broadcast_to(s.minimum, s.shape) for s in spec.values()])
        high = np.concatenate([np.broadcast_to(s.maximum, s.shape) for s in spec.values()])
        return collections.OrderedDict([(control.FLAT_OBSERVATION_KEY, specs.BoundedArray(
            low.shape, np.float32, low, high, name=control.FLAT_OBSERVATION_KEY))])

    def close(self) -> None:
        """Free the rendering contexts and unregister the World's tire forces."""
        self._physics.free()
        self._task.core.close()


def make_environment(
    opponent: OpponentSpec = None,
    random: int | np.random.RandomState | None = None,
    environment_kwargs: dict[str, Any] | None = None,
    task_defaults: dict[str, Any] | None = None,
    shield_observation: bool = False,
) -> RaceEnvironment:
    """A :class:`RaceEnvironment`: ``environment_kwargs`` holds ``control.Environment``
    arguments (:data:`ENVIRONMENT_ARGS`) and :class:`~mjrace.task.config.EnvConfig` overrides,
    applied over the task's own ``task_defaults``."""
    kwargs = dict(environment_kwargs or {})
    env_args = {k: kwargs.pop(k) for k in ENVIRONMENT_ARGS if k in kwargs}
    for key in ("control_timestep", "n_sub_steps"):
        if key in kwargs:
            raise ConfigError(
                f"environment_kwargs {key!r} is set by the race: use 'control_dt' (seconds) and "
                f"'physics_dt' instead"
            )
    n_cars = kwargs.pop("n_cars", None)
    if n_cars is None:
        n_cars = 1 if opponent is None else 2
    cfg = make_config(make_config(None, **(task_defaults or {})), n_cars=n_cars, **kwargs)
    core = RaceCore(cfg)
    task = RaceTask(core, opponent=opponent, random=random, shield_observation=shield_observation)
    physics = RacePhysics.from_world(core.world)
    return RaceEnvironment(physics, task, n_sub_steps=core.world.n_substeps, **env_args)


@SUITE.add("benchmarking", "multi_agent")
def head_to_head(
    random: int | np.random.RandomState | None = None,
    environment_kwargs: dict[str, Any] | None = None,
    opponent: OpponentSpec = "pure-pursuit",
) -> RaceEnvironment:
    """Race an opponent (a line follower by default) over the configured laps."""
    return make_environment(opponent=opponent, random=random, environment_kwargs=environment_kwargs)


@SUITE.add("benchmarking", "single_agent")
def time_trial(
    random: int | np.random.RandomState | None = None,
    environment_kwargs: dict[str, Any] | None = None,
) -> RaceEnvironment:
    """Drive the laps alone, as fast as possible."""
    return make_environment(opponent=None, random=random, environment_kwargs=environment_kwargs)


@SUITE.add("multi_agent", "hierarchical", "shielded")
def hierarchical(
    random: int | np.random.RandomState | None = None,
    environment_kwargs: dict[str, Any] | None = None,
    opponent: OpponentSpec = "pure-pursuit",
) -> RaceEnvironment:
    """The whole hierarchical stack around the learner: the MCTS planner's lane and speed
    targets in the observation, the CBF shield on its action at full strength
    (:data:`HIERARCHICAL_DEFAULTS`, which ``environment_kwargs`` may override), and the shield's interference ``|u - u_ref|`` in the
    observation (``shield_interference``) and in ``env.task.info["shield"]``."""
    return make_environment(
        opponent=opponent,
        random=random,
        environment_kwargs=environment_kwargs,
        task_defaults=HIERARCHICAL_DEFAULTS,
        shield_observation=True,
    )
