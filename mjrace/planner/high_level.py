"""The high-level planner the agents use: continuous car states in, lane and speed targets out.

:class:`HighLevelPlanner` builds the discrete game (:mod:`mjrace.planner.game`) once from a lane
grid and the cars' limits, maps each car's continuous state ``(s, e, v)`` to a discrete state at
its last passed checkpoint, and runs the MCTS (:mod:`mjrace.planner.mcts`) when the ego passes a
checkpoint; between checkpoints it returns the cached plan. The target for the low-level
controller is the lane centre offset ``e`` and the speed-bin mid-point of the planned state at
the next checkpoint.

It also keeps the race bookkeeping that belongs to the discrete picture: the ego's tire wear
(integrated with the game's wear model over the checkpoints it actually passes) and the count
of illegal lane changes (a change of discrete lane over a straight step), a metric of Thakkar
et al.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from mjrace.errors import ConfigError
from mjrace.planner.game import Game
from mjrace.planner.grid import LaneGridLike
from mjrace.planner.mcts import MCTSConfig, SearchResult, search
from mjrace.planner.rules import GameConfig, PlannerLimits
from mjrace.planner.state import PlayerState


@dataclass
class PlannerConfig:
    """Settings of the high-level planner."""

    game: GameConfig = field(default_factory=GameConfig)
    """The discrete game (bins, rules, objective, opponent model)."""
    mcts: MCTSConfig = field(default_factory=MCTSConfig)
    """The search (depth, budgets, exploration, seed)."""
    ignore_behind_m: float = 20.0
    """An opponent more than this far behind the ego (m along the centerline) is left out."""
    speed_floor: float = 0.5
    """Lowest speed (m/s) used to date the passing of the last checkpoint: t_k = t - ds / v."""
    obey_lane_rule: bool = False
    """Make the race's lane-change rule a rule of the game (``GameConfig.lane_rule_range_m``
    from the race's ``lane_rule_range_m``, in :func:`~mjrace.control.targets.build_planner`).
    Off by default: measured on 12 races of ``ours`` against ``mcts-lqr`` on the test tracks it
    did not lower the illegal lane changes (``ours`` 9 -> 10, ``mcts-lqr`` 15 -> 17: they come
    from the cars' tracking near lane boundaries, not from the plans) and ``ours`` hit the
    walls more (43 -> 53), for a policy trained without it. The training methods now train
    with it (``TargetConfig.obey_lane_rule``) and with the reward charging each illegal lane
    change (``RewardConfig.k_lane_rule``), so that plan and policy keep the same rule."""


@dataclass
class Plan:
    """One decision of the planner."""

    ego: list[PlayerState]
    """The ego's planned states; ``ego[0]`` is its discrete state at the last passed checkpoint."""
    opponent: list[PlayerState]
    """The opponent's predicted states (empty when no opponent is taken into account)."""
    targets: np.ndarray
    """``(len(ego) - 1, 2)``: lane-centre offset e (m) and target speed (m/s) at each planned
    checkpoint after the root."""
    search: SearchResult | None
    """The search statistics (``None`` when no search could run)."""

    @property
    def root_k(self) -> int:
        """The (unwrapped) checkpoint the plan starts at."""
        return self.ego[0].k


class HighLevelPlanner:
    """MCTS checkpoint planner for one ego car against one opponent.

    Args:
        lane_grid: the lane grid of the track (:class:`mjrace.planner.grid.LaneGridLike`).
        limits: the ego car's limits (e.g. ``PlannerLimits.from_car(car_params)``).
        config: planner settings.
        opponent_limits: the opponent car's limits (default: the same as the ego's).
    """

    def __init__(
        self,
        lane_grid: LaneGridLike,
        limits: PlannerLimits | None = None,
        config: PlannerConfig | None = None,
        opponent_limits: PlannerLimits | None = None,
    ) -> None:
        self.config = config or PlannerConfig()
        self.grid = lane_grid
        self.game = Game(lane_grid, limits, self.config.game, opponent_limits)
        self._edges = np.asarray(lane_grid.lane_edges, dtype=float)
        if self._edges.shape != (self.game.K, self.game.L + 1):
            raise ConfigError(
                f"lane grid: lane_edges must be ({self.game.K}, {self.game.L + 1}), "
                f"got {self._edges.shape}"
            )
        self.reset()

    # ---------------------------------------------------------------- state
    def reset(self) -> None:
        """Forget the cached plan and the race bookkeeping (call at the start of a race)."""
        self.plan_cache: Plan | None = None
        self.n_replans = 0
        self.illegal_lane_changes = 0
        self.wear = [0.0, 0.0]
        self._last: list[PlayerState | None] = [None, None]

    def checkpoint(self, s: float) -> int:
        """Unwrapped index of the last checkpoint passed at unwrapped arc length ``s``."""
        g = self.game
        lap = math.floor(s / g.track_length)
        s_mod = s - lap * g.track_length
        idx = int(np.searchsorted(g.checkpoint_s, s_mod, side="right")) - 1
        if idx < 0:
            idx += g.K
            lap -= 1
        return lap * g.K + idx

    def discretize(
        self, s: float, e: float, v: float, time: float, wear: float = 0.0
    ) -> PlayerState:
        """A car's discrete state at its last passed checkpoint.

        Lane: the lane whose edges at that checkpoint contain ``e`` (clipped to the outer
        lanes); speed bin: the bin containing ``v``; time: ``time - (s - s_k) / v`` (when the car
        passed the checkpoint, assuming its current speed).
        """
        for name, x in (("s", s), ("e", e), ("v", v), ("time", time)):
            if not math.isfinite(x):
                raise ConfigError(f"planner: car state {name} must be finite, got {x}")
        g = self.game
        k = self.checkpoint(s)
        kk = k % g.K
        lane = int(np.searchsorted(self._edges[kk], e, side="right")) - 1
        lane = min(max(lane, 0), g.L - 1)
        t_k = time - (s - g.S(k)) / max(abs(v), self.config.speed_floor)
        return PlayerState(k, lane, g.speed_bin(abs(v)), t_k, wear)

    def _observe(self, p: int, st: PlayerState) -> PlayerState:
        """Update wear and the illegal-lane-change count when car ``p`` passed checkpoints."""
        g = self.game
        last = self._last[p]
        if last is not None and st.k == last.k + 1:
            tab = g.tables(p, g.wear_bin(self.wear[p]))
            kk = last.k % g.K
            self.wear[p] += float(tab.dwear[kk, last.lane, st.lane, last.speed_bin, st.speed_bin])
            if p == 0 and st.lane != last.lane and g._straight_seg[kk]:
                self.illegal_lane_changes += 1
        if last is None or st.k != last.k:
            self._last[p] = st
        return dataclasses.replace(st, wear=self.wear[p])

    # ---------------------------------------------------------------- planning
    def plan(
        self,
        ego_s: float,
        ego_e: float,
        ego_v: float,
        opp_s: float | None = None,
        opp_e: float | None = None,
        opp_v: float | None = None,
        time: float = 0.0,
    ) -> Plan:
        """Search now from the cars' continuous states and return the plan (no caching).

        ``*_s`` is the unwrapped progress along the centerline (m), ``*_e`` the lateral offset
        (m, left +), ``*_v`` the speed (m/s); leave the opponent out with ``opp_s=None``.
        """
        ego = self.discretize(ego_s, ego_e, ego_v, time, self.wear[0])
        opp = None
        if opp_s is not None:
            if opp_e is None or opp_v is None:
                raise ConfigError("planner: opponent state needs opp_s, opp_e and opp_v")
            if ego_s - opp_s <= self.config.ignore_behind_m:
                opp = self.discretize(opp_s, opp_e, opp_v, time, self.wear[1])
        return self._search(ego, opp)

    def _search(self, ego: PlayerState, opp: PlayerState | None) -> Plan:
        cfg = self.config.mcts
        seq = np.random.SeedSequence([cfg.seed, ego.k % (1 << 31) if ego.k >= 0 else 0])
        run_cfg = dataclasses.replace(cfg, seed=int(seq.generate_state(1)[0]))
        match = self.game.match(ego, opp, cfg.depth)
        res = search(match, run_cfg)
        g = self.game
        tg = np.array(
            [[g.lane_offsets[s.k % g.K, s.lane], g.bin_mid[s.speed_bin]] for s in res.ego[1:]],
            dtype=float,
        ).reshape(-1, 2)
        self.n_replans += 1
        return Plan(ego=res.ego, opponent=res.opponent, targets=tg, search=res)

    def update(
        self,
        ego_s: float,
        ego_e: float,
        ego_v: float,
        opp_s: float | None = None,
        opp_e: float | None = None,
        opp_v: float | None = None,
        time: float = 0.0,
    ) -> Plan:
        """The current plan: replanned when the ego has passed a checkpoint, cached otherwise."""
        ego = self._observe(0, self.discretize(ego_s, ego_e, ego_v, time, self.wear[0]))
        opp = None
        if opp_s is not None:
            if opp_e is None or opp_v is None:
                raise ConfigError("planner: opponent state needs opp_s, opp_e and opp_v")
            o = self._observe(1, self.discretize(opp_s, opp_e, opp_v, time, self.wear[1]))
            if ego_s - opp_s <= self.config.ignore_behind_m:
                opp = o
        if self.plan_cache is None or self.plan_cache.root_k != ego.k:
            self.plan_cache = self._search(ego, opp)
        return self.plan_cache

    def target(
        self,
        ego_s: float,
        ego_e: float,
        ego_v: float,
        opp_s: float | None = None,
        opp_e: float | None = None,
        opp_v: float | None = None,
        time: float = 0.0,
    ) -> tuple[float, float]:
        """``(lane offset e, speed)`` to reach the next checkpoint with (see :meth:`update`).

        Falls back to the racing line (optimal lane, racing-line speed) when the plan has no
        step (the ego is boxed in).
        """
        plan = self.update(ego_s, ego_e, ego_v, opp_s, opp_e, opp_v, time)
        return self.targets_of(plan, 1)[0]

    def targets_of(self, plan: Plan, n: int) -> list[tuple[float, float]]:
        """The first ``n`` targets of ``plan``, padded with the racing line past its end."""
        g = self.game
        out = [(float(e), float(v)) for e, v in plan.targets[:n]]
        k = plan.root_k + len(out)
        while len(out) < n:
            k += 1
            kk = k % g.K
            out.append((float(g.lane_offsets[kk, g.optimal_lane[kk]]), float(g.raceline_speed[kk])))
        return out
