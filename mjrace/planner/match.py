"""One planning problem of the game: a root position, a horizon, the moves and the returns.

This is the interface :mod:`mjrace.planner.mcts` searches.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from mjrace.errors import ConfigError
from mjrace.planner.state import (
    _B,
    _DONE,
    _HIST,
    _K,
    _K0,
    _LANE,
    _LCOST,
    _NSTR,
    _STUCK,
    _T,
    _WEAR,
    PlayerState,
)

if TYPE_CHECKING:
    from mjrace.planner.game import Game


class Match:
    """One planning problem: tables of a :class:`Game`, a root position and a horizon.

    Implements what :mod:`mjrace.planner.mcts` needs: :meth:`mover`, :meth:`legal_moves`,
    :meth:`apply`, :meth:`returns`, :meth:`rollout`. A state is a pair ``(ego, opponent)`` of
    player tuples; the opponent is ``None`` without an opponent.
    """

    def __init__(
        self,
        game: Game,
        ego: PlayerState,
        opponent: PlayerState | None,
        depth: int,
        opponent_plan: Sequence[PlayerState] | None,
    ) -> None:
        cfg = game.config
        if depth < 1:
            raise ConfigError(f"planner depth must be >= 1, got {depth}")
        self.game = game
        self.depth = int(depth)
        self.k_h = ego.k + self.depth
        self.window = game.collision_window
        self.model = cfg.opponent_model if opponent is not None or opponent_plan else "none"
        self.objectives = (cfg.objective, cfg.opponent_objective or cfg.objective)
        self.w = (cfg.weights(self.objectives[0]), cfg.weights(self.objectives[1]))
        self.wear_bins = (game.wear_bin(ego.wear), game.wear_bin(opponent.wear) if opponent else 0)
        self.t0 = ego.time if opponent is None else min(ego.time, opponent.time)
        self._check_state(ego, "ego")
        e = self._player(ego, done=ego.k >= self.k_h)
        o = None
        if self.model in ("constant", "fixed"):
            if self.model == "constant":
                if opponent is None:
                    raise ConfigError("opponent model 'constant' needs the opponent's state")
                n = max(0, self.k_h - opponent.k) + 1
                opponent_plan = game.constant_plan(opponent, n)
            if not opponent_plan:
                raise ConfigError("opponent model 'fixed' needs an opponent plan")
            plan = list(opponent_plan)
            for i in range(1, len(plan)):
                if plan[i].k != plan[i - 1].k + 1:
                    raise ConfigError(
                        f"opponent plan: checkpoints must be consecutive (entry {i}: "
                        f"{plan[i - 1].k} -> {plan[i].k})"
                    )
            for s in plan:
                self._check_state(s, "opponent plan")
            hist = tuple((s.lane, s.time, s.speed_bin, s.wear) for s in plan)
            last = plan[-1]
            o = (
                last.k,
                last.lane,
                last.speed_bin,
                last.time,
                last.wear,
                0.0,
                0,
                hist,
                plan[0].k,
                True,
                False,
            )
        elif self.model != "none" and opponent is not None:
            self._check_state(opponent, "opponent")
            o = self._player(opponent, done=opponent.k >= self.k_h)
        self.root = (e, o)
        self.fixed_t_h = (
            self._time_at_horizon(o)
            if o is not None and self.model in ("constant", "fixed")
            else None
        )
        self.orders = self.objectives
        # Per-player flat caches of successor lists, indexed by ((k mod K) * L + lane) * B + b.
        self._succ = tuple(
            game.successor_cache(p, self.wear_bins[p], self.orders[p]) for p in (0, 1)
        )
        self._KLB = (game.K, game.L, game.n_speed_bins)
        self.lane_rule_range = cfg.lane_rule_range_m

    def _check_state(self, s: PlayerState, who: str) -> None:
        g = self.game
        if not 0 <= s.lane < g.L:
            raise ConfigError(f"{who}: lane {s.lane} outside [0, {g.L})")
        if not 0 <= s.speed_bin < g.n_speed_bins:
            raise ConfigError(f"{who}: speed bin {s.speed_bin} outside [0, {g.n_speed_bins})")
        if not math.isfinite(s.time):
            raise ConfigError(f"{who}: time must be finite")

    @staticmethod
    def _player(s: PlayerState, done: bool) -> tuple:
        hist = ((s.lane, s.time, s.speed_bin, s.wear),)
        return (s.k, s.lane, s.speed_bin, s.time, s.wear, 0.0, 0, hist, s.k, done, False)

    # ---------------------------------------------------------------- game interface
    def mover(self, state: tuple) -> int:
        """Who moves: 0 ego, 1 opponent, -1 when the game is over."""
        e, o = state
        if o is None or o[_DONE]:
            return -1 if e[_DONE] else 0
        if e[_DONE]:
            return 1 if o[_T] < e[_T] else -1
        return 0 if e[_T] <= o[_T] else 1

    def legal_moves(self, state: tuple, p: int) -> list:
        """Moves of player ``p`` that the car can make and the collision rule allows."""
        P = state[p]
        Q = state[1 - p]
        K, L, B = self._KLB
        k = P[_K]
        lane = P[_LANE]
        key = ((k % K) * L + lane) * B + P[_B]
        moves = self._succ[p][key]
        if moves is None:
            moves = self.game.moves(p, self.wear_bins[p], k, lane, P[_B], self.orders[p])
            self._succ[p][key] = moves
        if Q is None:
            return moves
        rule = self.lane_rule_range
        if rule is not None and self.game._straight[k % K] and abs(self.game.S(k) - self.game.S(Q[_K])) < rule:
            keep = [m for m in moves if m[0] == lane]
            if keep:  # the race's lane-change rule: no change over a straight with a rival near
                moves = keep
        qh = Q[_HIST]
        i2 = k + 1 - Q[_K0]
        if i2 < 0 or i2 >= len(qh):
            return moves
        ql2, qt2 = qh[i2][0], qh[i2][1]
        w = self.window
        t = P[_T]
        if t - qt2 >= w:
            return moves  # arrives later than the window whatever the move, and no swap
        swap_lane = -1
        if 1 <= i2 and qh[i2 - 1][0] == lane:
            swap_lane = ql2
            dt_prev = t - qh[i2 - 1][1]
        out = []
        for m in moves:
            if m[0] == ql2:
                t2 = t + m[2]
                if -w < t2 - qt2 < w:
                    continue
                if swap_lane == m[0] and dt_prev * (t2 - qt2) < 0:
                    continue
            out.append(m)
        return out

    def apply(self, state: tuple, p: int, m: tuple) -> tuple:
        """The state after player ``p`` makes move ``m``."""
        P = state[p]
        k2 = P[_K] + 1
        t2 = P[_T] + m[2]
        wear2 = P[_WEAR] + m[3]
        new = (
            k2,
            m[0],
            m[1],
            t2,
            wear2,
            P[_LCOST] + m[4],
            P[_NSTR] + m[5],
            P[_HIST] + ((m[0], t2, m[1], wear2),),
            P[_K0],
            k2 >= self.k_h,
            False,
        )
        return (new, state[1]) if p == 0 else (state[0], new)

    def stuck(self, state: tuple, p: int) -> tuple:
        """The state where player ``p``, left with no legal move, drops out (dead end)."""
        P = state[p]
        new = P[:_DONE] + (True, True)
        return (new, state[1]) if p == 0 else (state[0], new)

    def _time_at_horizon(self, P: tuple) -> float:
        """The player's time at the horizon checkpoint (recorded, or extrapolated)."""
        i = self.k_h - P[_K0]
        h = P[_HIST]
        if 0 <= i < len(h):
            return h[i][1]
        return P[_T] + self.game.raceline_time(P[_K], self.k_h)

    def returns(self, state: tuple) -> tuple[float, float]:
        """``(-cost_ego, -cost_opponent)`` of a finished game (see :class:`ObjectiveWeights`)."""
        e, o = state
        te = self._time_at_horizon(e)
        if o is None:
            to = self.t0
        elif self.fixed_t_h is not None:
            to = self.fixed_t_h
        else:
            to = self._time_at_horizon(o)
        r = []
        dead = self.game.config.dead_end_cost
        for P, w, t_self, t_other in ((e, self.w[0], te, to), (o, self.w[1], to, te)):
            if P is None:
                r.append(0.0)
                continue
            c = w.lane * P[_LCOST] + w.straight_change * P[_NSTR] + w.time * (t_self - t_other)
            if w.wear:
                c += w.wear * (P[_WEAR] - P[_HIST][0][3])
            if P[_STUCK]:
                c += dead
            r.append(-c)
        return r[0], r[1]

    def rollout(self, state: tuple, random: Callable[[], float], epsilon: float) -> tuple:
        """Play the default policy to the end of the game and return the final state.

        The default policy takes the first (best-ranked) legal move, or for the ego with
        probability ``epsilon`` a uniformly drawn legal one; the opponent's rollout moves are
        deterministic (its choices are explored in the tree), which keeps the noise it adds to
        the ego's returns low. ``random`` draws U(0, 1).
        """
        while True:
            p = self.mover(state)
            if p < 0:
                return state
            moves = self.legal_moves(state, p)
            if not moves:
                state = self.stuck(state, p)
                continue
            m = moves[0]
            if epsilon > 0.0 and p == 0 and len(moves) > 1:
                u = random()
                if u < epsilon:
                    m = moves[int(u / epsilon * len(moves)) % len(moves)]
            state = self.apply(state, p, m)

    def greedy_rollout(self, state: tuple, ego_order: str) -> tuple:
        """A deterministic default-policy game in which the ego ranks its moves by
        ``ego_order`` (``raceline`` or ``min_time``); the search starts from these so that its
        plan is never worse than either greedy line."""
        own = self._succ
        g = self.game
        self._succ = (g.successor_cache(0, self.wear_bins[0], ego_order), own[1])
        saved = self.orders
        self.orders = (ego_order, saved[1])
        try:
            return self.rollout(state, lambda: 1.0, 0.0)
        finally:
            self._succ = own
            self.orders = saved

    def forced(self, p: int) -> bool:
        """Whether player ``p``'s moves are decided by the default policy, not by the tree."""
        return p == 1 and self.model == "greedy"

    def trajectory(self, state: tuple, p: int) -> list[PlayerState]:
        """Player ``p``'s states in ``state``'s history, root first."""
        P = state[p]
        if P is None:
            return []
        k0 = P[_K0]
        return [PlayerState(k0 + i, h[0], h[2], h[1], h[3]) for i, h in enumerate(P[_HIST])]
