"""``mcts-lqr``: the paper's classical baseline, the MCTS plan tracked by the LQR.

The agent keeps its own high-level planner (:func:`~mjrace.control.targets.build_planner`,
raceline objective) on equally spaced checkpoints of the track, replans whenever it passes one
(against the nearest rival), and hands the planned target, the lane centre offset and the speed at
the next checkpoint, to a low-level tracker (``lqr``) through ``AgentObservation.target``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mjrace.control.agent import Agent, AgentContext, AgentObservation
from mjrace.control.lqr import LQRAgent, LQRConfig
from mjrace.control.offset_path import (
    OffsetPath,
    OffsetPathConfig,
    heading_deviation,
    raceline_speeds,
    smoothstep_deviation,
)
from mjrace.control.pure_pursuit import PurePursuitAgent
from mjrace.control.targets import build_planner, planner_target
from mjrace.errors import ConfigError
from mjrace.planner.high_level import HighLevelPlanner
from mjrace.raceline import compute_raceline

#: The low-level trackers a hierarchical agent can hand its targets to, by name. The plan keeps
#: the car off its rival at its checkpoints (the game's collision rule); between them, and when
#: the rival does not do what the game predicted, the LQR's car following
#: (``LQRConfig.follow_time_headway_s``) brakes for a car ahead in its lane: without it,
#: ``mcts-lqr`` drove into ``lqr`` off the grid (64 rear-end contacts in 100 races on 50
#: generated tracks; 38 with it, and 39 of the 50 tracks passed instead of 34).
TRACKERS: dict[str, Callable[[], Agent]] = {
    "lqr": lambda: LQRAgent(LQRConfig()),
    "pure-pursuit": PurePursuitAgent,
}


#: When a plan's speed caps the tracker (:attr:`HierarchicalConfig.plan_speed_cap`).
PLAN_SPEED_CAPS = ("slowdown", "always", "never")


@dataclass(frozen=True)
class HierarchicalConfig:
    """Settings of a planner + tracker agent.

    Attributes:
        objective: planner objective, ``"raceline"`` (ours) or ``"min_time"`` (Thakkar et al.).
        low_level: the tracker that follows the planned targets, a name of :data:`TRACKERS`.
        n_lanes: lanes per checkpoint.
        checkpoint_spacing_m: checkpoint spacing when the race does not provide its own.
        iterations: MCTS iterations per decision.
        follow_raceline_in_optimal_lane: when the plan keeps to the lane the racing line crosses,
            track the racing line itself instead of that lane's centre, except beside the rival.
        rival_lanes_beside, rival_beside_lengths: beside the rival means its predicted
            passage of the planned checkpoint is within ``rival_beside_lengths`` car lengths
            (in time, at the planned speed) of the car's and its lane within
            ``rival_lanes_beside`` lanes of the planned lane: there the path keeps to the lane's
            centre (the racing line may run along the lane's edge, next to the rival's). It
            once kept to lane centres wherever a rival was in the plan: on a wide circuit
            (Austin, 11-27 m, lanes 2-5 m wide) the centres of the lanes the racing line
            crosses are a staircase 1-2.7 m either side of it, whose own speed profile held
            ``mcts-lqr`` at 12-15 m/s for 160 s with the rival queued behind it.
        rival_range_m: a rival further than this along the track (ahead or behind) does not
            interact with the plan's horizon: the plan's lanes then only discretise the racing
            line, and the car follows the racing line itself.
        merge_slope: steepest lateral slope (metres sideways per metre along the track) of the
            path back onto the racing line, from the start grid or after a manoeuvre.
        lane_change_accel_fraction: a plan's path moves sideways (relative to the racing line)
            with at most this fraction of the car's grip ``(D_f + D_r) / m`` as lateral
            acceleration at the car's speed: a smoothstep of ``d`` metres over ``l`` metres
            bends by up to ``6 d / l^2``, so at speed ``v`` one checkpoint interval allows
            ``d <= a l^2 / (6 v^2)`` and the lane is reached over more checkpoints. The path also
            starts where the car is (its deviation there, no bend), not at the plan's root
            checkpoint behind it: a lane change of 1.4 m over 10 m at 20 m/s asked 0.04 1/m of
            the h2h car at once, with full braking, and spun it.
        plan_speed_cap: when the plan's next speed bin caps the tracker's speed (the bin's top),
            with a rival in the plan: ``"slowdown"`` only when that bin is below the bin the
            car was in at the plan's root (the plan asks it to slow down), ``"always"``, or
            ``"never"``. The game's bins are equal in speed and a move to a faster bin needs
            every speed of the bin to reach it within one checkpoint interval (the paper's
            rule), so a plan can only keep a car in its bin where the car could accelerate
            through it: with the ``formula`` car (7 m/s bins, 3.4 m/s^2, checkpoints 10 m
            apart) no plan leaves the 7-14 m/s bin, which ``"always"`` made the car's top
            speed with a rival in the plan.
    """

    objective: str = "raceline"
    low_level: str = "lqr"
    n_lanes: int = 5
    checkpoint_spacing_m: float = 10.0
    iterations: int = 200
    follow_raceline_in_optimal_lane: bool = True
    rival_lanes_beside: int = 1
    rival_beside_lengths: float = 1.5
    rival_range_m: float = 25.0
    merge_slope: float = 0.25
    lane_change_accel_fraction: float = 0.25
    plan_speed_cap: str = "slowdown"

    def __post_init__(self) -> None:
        if self.plan_speed_cap not in PLAN_SPEED_CAPS:
            raise ConfigError(
                f"HierarchicalConfig.plan_speed_cap must be one of {PLAN_SPEED_CAPS}, got {self.plan_speed_cap!r}"
            )
        for name in ("rival_lanes_beside", "rival_beside_lengths"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"HierarchicalConfig.{name} must be >= 0, got {getattr(self, name)}")


class HierarchicalAgent:
    """High-level MCTS planner + low-level tracker (see the module docstring)."""

    name = "mcts-lqr"

    def __init__(self, config: HierarchicalConfig | None = None, **overrides) -> None:
        self.config = dataclasses.replace(config or HierarchicalConfig(), **overrides)
        if self.config.low_level not in TRACKERS:
            raise ConfigError(f"unknown low-level tracker {self.config.low_level!r}; valid: {', '.join(TRACKERS)}")
        self.tracker = TRACKERS[self.config.low_level]()
        self.planner: HighLevelPlanner | None = None
        self._s: np.ndarray | None = None
        self._progress: np.ndarray | None = None

    def reset(self, context: AgentContext, seed: int | None = None) -> None:
        cfg = self.config
        core = context.extras.get("core")
        track, raceline = context.track, context.raceline
        if raceline is None:
            raceline = compute_raceline(track, car=context.car)
        n_cp = core.race.n_checkpoints if core is not None else max(
            4, int(round(track.length / cfg.checkpoint_spacing_m))
        )
        self.planner = build_planner(
            track, raceline, context.car, n_cp, cfg.objective, cfg.n_lanes, cfg.iterations,
            seed=0 if seed is None else int(seed), race_config=None if core is None else core.race.config,
        )
        self.track = track
        self.index = context.index
        self._s = None
        self._progress = None
        self.tracker.reset(dataclasses.replace(context, raceline=raceline), seed=seed)
        self.car = context.car
        self._path_cfg = OffsetPathConfig()
        self._grid = track.sample(self._path_cfg.step_m)
        self._base = np.asarray(raceline.offset_at(self._grid), dtype=float)
        self._dev = np.zeros(len(self._grid))
        self._raceline_path = OffsetPath.from_raceline(track, context.car, raceline, self._path_cfg)
        self._base_speed = raceline_speeds(track, raceline, self._grid, self._base)
        self._path = self._raceline_path
        self._plan_id: tuple[int, bool] | None = None
        self._merged = False
        self._ramp_end: float | None = None

    def _frenet(self, states: np.ndarray, progress: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Centerline e of every car and their unwrapped progress (own estimate if not given)."""
        n = len(states)
        if self._s is None:
            s0, _ = self.track.to_frenet(states[:, :2], yaw=states[:, 2])
            self._s = np.asarray(s0, dtype=float).reshape(n)
            self._progress = np.array([self.track.progress_delta(v, 0.0) for v in self._s])
        assert self._progress is not None  # set together with self._s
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
        assert self.planner is not None and self._s is not None  # set by reset and _frenet
        i = observation.index
        gaps = [abs(float(progress[j]) - float(progress[i])) for j in range(len(states)) if j != i]
        near = bool(gaps) and min(gaps) < self.config.rival_range_m
        if not self._merged:
            # From the grid: the path starts where the car is, along its heading, and merges onto
            # the line (a full-lock approach from a standstill overshoots it; the trackers' own
            # rule, LQRConfig.merge); with a rival alongside, the plan's first path starts there
            # too and moves to the planned lanes within the car's grip.
            self._merged = True
            s_i = float(self._s[i])
            self._dev = self._leave_along_heading(s_i, float(e[i]), float(states[i, 2]))
        planner_target(self.planner, i, states, progress, e, observation.time)
        plan = self.planner.plan_cache
        if plan is not None and (id(plan), near) != self._plan_id:
            self._plan_id = (id(plan), near)
            self._path = self._plan_path(plan, float(states[i, 3])) if near else self._back_to_line(plan)
        v_cap = self._speed_cap(plan)
        # On the racing line itself, the tracker follows the line's own smooth geometry (lane
        # mode) rather than its resampled offset copy, whose curvature is noisier.
        path = None if self._path is self._raceline_path else self._path
        ob = dataclasses.replace(observation, target=np.array([math.nan, v_cap]), path=path)
        return self.tracker.act(ob)

    def _speed_cap(self, plan) -> float:
        """The tracker's speed cap from the plan (``nan``: none; see
        :attr:`HierarchicalConfig.plan_speed_cap`)."""
        mode = self.config.plan_speed_cap
        if plan is None or len(plan.ego) < 2 or not plan.opponent or mode == "never":
            return math.nan
        b_next = plan.ego[1].speed_bin
        if mode == "slowdown" and b_next >= plan.ego[0].speed_bin:
            return math.nan
        assert self.planner is not None  # a plan exists
        return float(self.planner.game.bin_hi[b_next])

    def _leave_along_heading(self, s_i: float, e_i: float, yaw: float) -> np.ndarray:
        """The deviation profile of the straight line the car is on (where it is, along its
        heading; on the grid: the lane it stands in), for the next path to start from."""
        L = self.track.length
        d0 = e_i - float(np.interp(s_i % L, self._grid, self._base, period=L))
        angle = yaw - self._raceline_path.at(s_i)[1]
        return heading_deviation(self._grid, L, s_i, d0, angle)

    def _back_to_line(self, plan) -> OffsetPath:
        """No rival near: blend whatever deviation is left back to the racing line."""
        assert self.planner is not None  # only called from act, after reset
        g = self.planner.game
        L = self.track.length
        s_root = float(g.S(plan.root_k))
        if self._ramp_end is not None and s_root < self._ramp_end:
            return self._path  # already on the way back: keep that ramp (rebuilding shortens nothing)
        d0 = float(np.interp(s_root % L, self._grid, self._dev, period=L))
        if abs(d0) < 1e-6 or self._ramp_end is not None:
            self._ramp_end = None
            self._dev[:] = 0.0
            return self._raceline_path
        ramp = max(2.0 * L / g.K, abs(d0) / self.config.merge_slope)
        self._ramp_end = s_root + ramp
        self._dev = smoothstep_deviation(self._grid, L, [s_root, s_root + ramp], [d0, 0.0],
                                         lead_in=self._path_cfg.lead_in_m)
        v_limit = np.where(np.abs(self._dev) < 1e-6, self._base_speed, np.nan)
        return OffsetPath(self.track, self.car, self._base + self._dev, self._path_cfg, v_limit=v_limit)

    def _plan_path(self, plan, speed: float) -> OffsetPath:
        """The plan as a path: the racing line, moved to the planned lane at each planned
        checkpoint whose lane is not the one the racing line crosses (C1 blends in between),
        from where the car is and within what it can take at ``speed`` (its forward speed)."""
        assert self.planner is not None and self._s is not None  # only called from act, after reset
        g = self.planner.game
        L = self.track.length
        self._ramp_end = None
        s_root = float(g.S(plan.root_k))
        s_car = s_root + (float(self._s[self.index]) - s_root) % L
        if s_car - s_root > 0.5 * L:  # the car is (just) behind the root checkpoint
            s_car -= L
        s_car = max(s_car, s_root)
        knots_s = [s_car]
        knots_d = [float(np.interp(s_car % L, self._grid, self._dev, period=L))]
        v2 = max(speed, 1.0) ** 2
        a_dev = self.config.lane_change_accel_fraction * (float(self.car.D_f) + float(self.car.D_r)) / float(self.car.m)
        moved = False
        # Next to the rival's predicted lane, keep to lane centres: the racing line may run
        # along the edge of the planned lane, beside the rival's.
        shortcut = self.config.follow_raceline_in_optimal_lane
        rival_lanes = self._rival_lanes(plan)
        for st in plan.ego[1:]:
            kk = st.k % g.K
            s_k = float(g.S(st.k))
            if s_k <= knots_s[-1] + 1e-6:
                continue  # a planned checkpoint the car has already passed
            if shortcut and st.lane == int(g.optimal_lane[kk]) and not self._beside(st, rival_lanes):
                d = 0.0
            else:
                d = float(g.lane_offsets[kk, st.lane]) - float(np.interp(s_k % L, self._grid, self._base, period=L))
            # no more sideways motion over this interval than the car can take at its speed
            span = s_k - knots_s[-1]
            reach = a_dev * span * span / (6.0 * v2)
            d = knots_d[-1] + min(max(d - knots_d[-1], -reach), reach)
            moved = moved or abs(d) > 1e-6
            knots_s.append(s_k)
            knots_d.append(d)
        # back to the racing line after the plan, over a length the car can take at its speed
        back = max(knots_s[-1] - knots_s[-2] if len(knots_s) > 1 else 10.0,
                   math.sqrt(6.0 * abs(knots_d[-1]) * v2 / a_dev))
        knots_s.append(knots_s[-1] + back)
        knots_d.append(0.0)
        if not moved and abs(knots_d[0]) < 1e-6:
            self._dev[:] = 0.0
            return self._raceline_path
        self._dev = smoothstep_deviation(self._grid, L, knots_s, knots_d, lead_in=self._path_cfg.lead_in_m)
        on_line = np.abs(self._dev) < 1e-6
        v_limit = np.where(on_line, self._base_speed, np.nan)
        return OffsetPath(self.track, self.car, self._base + self._dev, self._path_cfg, v_limit=v_limit)

    @staticmethod
    def _rival_lanes(plan) -> dict[int, tuple[int, float]]:
        """The rival's predicted ``(lane, time)`` at each checkpoint of the plan (unwrapped index)."""
        return {st.k: (st.lane, st.time) for st in plan.opponent}

    def _beside(self, st, rival_lanes: dict[int, tuple[int, float]]) -> bool:
        """Whether the rival is predicted beside planned state ``st``: at its checkpoint within
        ``rival_beside_lengths`` car lengths (in time, at the planned speed) and
        ``rival_lanes_beside`` lanes of it."""
        rival = rival_lanes.get(st.k)
        if rival is None:
            return False
        assert self.planner is not None  # only called from act, after reset
        v = max(float(self.planner.game.bin_mid[st.speed_bin]), 1.0)
        gap = abs(rival[1] - st.time) * v
        return gap <= self.config.rival_beside_lengths * float(self.car.length) and \
            abs(rival[0] - st.lane) <= self.config.rival_lanes_beside

    @property
    def illegal_lane_changes(self) -> int:
        return 0 if self.planner is None else self.planner.illegal_lane_changes
