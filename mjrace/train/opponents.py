"""Opponents for training: a pool of classical drivers at varied speed and policy snapshots.

Every training environment's opponent (car 1) is a :class:`PoolOpponent`: at each episode reset
it draws one member of the pool with the episode's seed. Members are

* ``follower`` — :class:`RacelineFollower`, a pure-pursuit driver on the racing line with the
  racing line's speed scaled by a factor drawn from ``speed_range`` (slow opponents teach
  overtaking, fast ones defending);
* any registered agent name (``pure-pursuit``, ``lqr``, ``mcts-lqr`` ...), when registered;
* ``snapshot`` — an earlier snapshot of the policy being trained (self-play), loaded from the
  files the trainer writes (:meth:`PoolOpponent.set_snapshots`, called through
  ``VecEnv.env_method`` in every worker).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mjrace.agents import agent_names, make_agent
from mjrace.agents.policy import PolicyAgent
from mjrace.control.agent import AgentContext, AgentObservation


@dataclass(frozen=True)
class FollowerConfig:
    """Gains of the racing-line follower.

    Attributes:
        lookahead_s: pure-pursuit look-ahead time, seconds of travel at the current speed.
        lookahead_min_m: shortest look-ahead distance, metres.
        k_speed: throttle per m/s of speed error.
        speed_factor: the racing line's speed is multiplied by this.
        v_min_mps: lowest commanded speed (so that the car always moves).
    """

    lookahead_s: float = 0.35
    lookahead_min_m: float = 2.0
    k_speed: float = 0.5
    speed_factor: float = 0.8
    v_min_mps: float = 3.0


class RacelineFollower:
    """Pure pursuit on the racing line at a fraction of the racing line's speed."""

    name = "follower"

    def __init__(self, config: FollowerConfig | None = None) -> None:
        self.config = config or FollowerConfig()
        self.speed_factor = self.config.speed_factor

    def reset(self, context: AgentContext, seed: int | None = None) -> None:
        self.path = context.raceline.path
        self.speed = context.raceline.speed
        self.wheelbase = float(context.car.l_f + context.car.l_r)
        self.delta_max = float(context.car.delta_max)
        self.s: float | None = None

    def act(self, observation: AgentObservation) -> np.ndarray:
        cfg = self.config
        x, y, yaw, vx = (float(v) for v in observation.ego[:4])
        if self.s is None:
            self.s = float(np.asarray(self.path.to_frenet(np.array([[x, y]]))[0]).reshape(-1)[0])
        self.s, _ = self.path.project_near(x, y, self.s)
        look = max(cfg.lookahead_min_m, cfg.lookahead_s * vx)
        px, py = (float(v) for v in np.asarray(self.path.xy(self.s + look)).reshape(-1)[:2])
        dx, dy = px - x, py - y
        alpha = math.atan2(dy, dx) - yaw
        dist = math.hypot(dx, dy)
        delta = math.atan2(2.0 * self.wheelbase * math.sin(alpha), max(dist, 1e-3))
        v_t = max(cfg.v_min_mps, self.speed_factor * float(np.asarray(self.speed(self.s + 0.5 * look)).reshape(-1)[0]))
        throttle = cfg.k_speed * (v_t - vx)
        return np.clip(np.array([throttle, delta / self.delta_max]), -1.0, 1.0)


@dataclass(frozen=True)
class PoolConfig:
    """The opponent pool of a training run.

    Attributes:
        agents: registered agent names drawn as opponents (besides the follower); names that are
            not registered in this installation are skipped.
        follower_weight: relative chance of the racing-line follower.
        agent_weight: relative chance of each named agent.
        snapshot_weight: relative chance of a policy snapshot (self-play), once one exists.
        speed_range: the follower's speed factor is drawn uniformly from this range.
        max_snapshots: how many of the most recent snapshots stay in the pool.
    """

    agents: tuple[str, ...] = ()
    follower_weight: float = 1.0
    agent_weight: float = 1.0
    snapshot_weight: float = 1.0
    speed_range: tuple[float, float] = (0.5, 0.95)
    max_snapshots: int = 3


class PoolOpponent:
    """An opponent that is a different member of the pool each episode (drawn at reset)."""

    name = "pool"

    def __init__(self, config: PoolConfig) -> None:
        self.config = config
        known = set(agent_names())
        self.agents = [make_agent(a) for a in config.agents if a in known]
        self.follower = RacelineFollower()
        self.snapshots: list = []
        self.snapshot_paths: list[str] = []
        self.current = self.follower
        self.current_name = "follower"

    def set_snapshots(self, paths: list[str]) -> int:
        """Use the policy snapshot files ``paths`` (newest last); returns how many are loaded."""

        paths = list(paths)[-self.config.max_snapshots:]
        if paths != self.snapshot_paths:
            self.snapshots = [PolicyAgent.from_file(p) for p in paths]
            self.snapshot_paths = paths
        return len(self.snapshots)

    def reset(self, context: AgentContext, seed: int | None = None) -> None:
        cfg = self.config
        rng = np.random.default_rng(seed)
        members: list = [("follower", self.follower)]
        weights = [cfg.follower_weight]
        for a in self.agents:
            members.append((getattr(a, "name", "agent"), a))
            weights.append(cfg.agent_weight)
        for k, s in enumerate(self.snapshots):
            members.append((f"snapshot-{k}", s))
            weights.append(cfg.snapshot_weight / len(self.snapshots))
        w = np.asarray(weights, dtype=float)
        k = int(rng.choice(len(members), p=w / w.sum()))
        self.current_name, self.current = members[k]
        if self.current is self.follower:
            lo, hi = cfg.speed_range
            self.follower.speed_factor = float(rng.uniform(lo, hi))
        self.current.reset(context, seed=seed)

    def act(self, observation: AgentObservation) -> np.ndarray:
        return np.asarray(self.current.act(observation), dtype=float)
