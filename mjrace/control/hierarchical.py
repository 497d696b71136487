"""``mcts-lqr``: the paper's classical baseline, the MCTS plan tracked by the LQR.

The agent keeps its own high-level planner (:func:`~mjrace.control.planner_targets.build_planner`,
raceline objective) on equally spaced checkpoints of the track, replans whenever it passes one
(against the nearest rival), and hands the planned target, the lane centre offset and the speed at
the next checkpoint, to a low-level tracker (``lqr``) through ``AgentObservation.target``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from mjrace.control.agent import AgentContext, AgentObservation, make_agent, register_agent
from mjrace.control.planner_targets import build_planner, planner_target


@dataclass(frozen=True)
class HierarchicalConfig:
    """Settings of a planner + tracker agent.

    Attributes:
        objective: planner objective, ``"raceline"`` (ours) or ``"min_time"`` (Thakkar et al.).
        low_level: agent name of the tracker that follows the planned targets.
        n_lanes: lanes per checkpoint.
        checkpoint_spacing_m: checkpoint spacing when the race does not provide its own.
        iterations: MCTS iterations per decision.
    """

    objective: str = "raceline"
    low_level: str = "lqr"
    n_lanes: int = 5
    checkpoint_spacing_m: float = 10.0
    iterations: int = 200


class HierarchicalAgent:
    """High-level MCTS planner + low-level tracker (see the module docstring)."""

    name = "mcts-lqr"

    def __init__(self, config: HierarchicalConfig | None = None, **overrides) -> None:
        self.config = dataclasses.replace(config or HierarchicalConfig(), **overrides)
        self.tracker = make_agent(self.config.low_level)
        self.planner = None
        self._s = None
        self._progress = None

    def reset(self, context: AgentContext, seed: int | None = None) -> None:
        cfg = self.config
        core = context.extras.get("core")
        track, raceline = context.track, context.raceline
        if raceline is None:
            from mjrace.raceline import compute_raceline

            raceline = compute_raceline(track, car=context.car)
        n_cp = core.race.n_checkpoints if core is not None else max(
            4, int(round(track.length / cfg.checkpoint_spacing_m))
        )
        self.planner = build_planner(
            track, raceline, context.car, n_cp, cfg.objective, cfg.n_lanes, cfg.iterations,
            seed=0 if seed is None else int(seed),
        )
        self.track = track
        self.index = context.index
        self._s = None
        self._progress = None
        self.tracker.reset(dataclasses.replace(context, raceline=raceline), seed=seed)

    def _frenet(self, states: np.ndarray, progress: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Centerline e of every car and their unwrapped progress (own estimate if not given)."""
        n = len(states)
        if self._s is None:
            s0, _ = self.track.to_frenet(states[:, :2])
            self._s = np.asarray(s0, dtype=float).reshape(n)
            self._progress = np.array([self.track.progress_delta(v, 0.0) for v in self._s])
        e = np.zeros(n)
        L = self.track.length
        for i in range(n):
            s_i, e[i] = self.track.project_near(float(states[i, 0]), float(states[i, 1]), float(self._s[i]))
            self._progress[i] += (s_i - self._s[i] + 0.5 * L) % L - 0.5 * L
            self._s[i] = s_i
        return e, (self._progress if progress is None else np.asarray(progress, dtype=float))

    def act(self, observation: AgentObservation) -> np.ndarray:
        states = observation.states
        e, progress = self._frenet(states, observation.s)
        target = planner_target(self.planner, observation.index, states, progress, e, observation.time)
        ob = dataclasses.replace(observation, target=np.asarray(target, dtype=float))
        return self.tracker.act(ob)

    @property
    def illegal_lane_changes(self) -> int:
        return 0 if self.planner is None else self.planner.illegal_lane_changes


@register_agent("mcts-lqr", "the paper's classical baseline: MCTS plan (raceline objective) tracked by LQR")
def _mcts_lqr(**kwargs) -> HierarchicalAgent:
    return HierarchicalAgent(**kwargs)
