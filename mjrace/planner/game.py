"""The discrete two-player racing game of the high-level planner (paper, "High level planner").

Each player's state is ``(checkpoint k, lane, speed bin, time, tire wear)``. A move goes one
checkpoint forward (``k -> k + 1``, strictly), to a lane within reach and a speed bin reachable
under the car's acceleration limits; the time advances with 1-D kinematics on the mean of the
two bins' mid-speeds. The player with the smaller time moves next. A move that lands on the
same ``(checkpoint, lane)`` as the other player within ``m * T`` seconds of the other player's
time there is forbidden (the paper's collision rule); so is overtaking *inside* a lane (both
players in the same lane at ``k`` and at ``k + 1`` with their order swapped), which the
checkpoint-only rule misses when the speeds differ a lot.

Everything that does not depend on the particular planning problem (distances, feasible
successors, step times, wear increments, which states can still brake for what lies ahead) is
precomputed once per car and grip level, as numpy arrays, then turned lazily into small Python
lists of move tuples, so that a move in a tree search costs a few microseconds.

Layout: :class:`Game` holds the tables; :meth:`Game.match` makes a
:class:`~mjrace.planner.match.Match`, one planning problem from a root position with a horizon,
which is what :mod:`mjrace.planner.mcts` searches. The rules live in :mod:`mjrace.planner.rules`,
the lane grid in :mod:`mjrace.planner.grid`, the player state in :mod:`mjrace.planner.state`.

Conventions: lane index 0 is the rightmost lane (most negative offset ``e``; ``e > 0`` is left);
checkpoint indices are unwrapped (they count laps: ``k`` and ``k + K`` are the same place one
lap apart); times are seconds of race time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from mjrace.errors import ConfigError
from mjrace.planner.grid import LaneGridLike
from mjrace.planner.match import Match
from mjrace.planner.rules import (
    GameConfig,
    PlannerLimits,
)
from mjrace.planner.state import (
    PlayerState,
)


@dataclass
class _Tables:
    """Per car and grip level: successor lists built lazily from the numpy masks."""

    trans: np.ndarray  # (K, L, B, L, B) bool: feasible (before viability)
    viable: np.ndarray  # (K, L, B) bool
    dt: np.ndarray  # (K, L, L, B, B)
    dwear: np.ndarray  # (K, L, L, B, B)
    cap: np.ndarray  # (K, L) speed cap m/s
    lists: dict[tuple[int, str], list] = field(default_factory=dict)


class Game:
    """The discrete game on one lane grid: bins, tables, rules, and costs.

    Args:
        grid: the lane grid (:class:`LaneGridLike`).
        limits: the ego car's limits.
        config: the game configuration.
        opponent_limits: the opponent car's limits (default: the same car).
    """

    def __init__(
        self,
        grid: LaneGridLike,
        limits: PlannerLimits | None = None,
        config: GameConfig | None = None,
        opponent_limits: PlannerLimits | None = None,
    ) -> None:
        self.config = config or GameConfig()
        self.limits = (limits or PlannerLimits(), opponent_limits or limits or PlannerLimits())
        self._read_grid(grid)
        cfg = self.config
        vtop = cfg.v_bins_max or max(lim.v_max for lim in self.limits)
        B = cfg.n_speed_bins
        self.n_speed_bins = B
        self.bin_width = vtop / B
        self.bin_lo = np.arange(B) * self.bin_width
        self.bin_hi = self.bin_lo + self.bin_width
        self.bin_mid = self.bin_lo + 0.5 * self.bin_width
        self._mid = self.bin_mid.tolist()
        self._tables: dict[tuple[int, int], _Tables] = {}
        self._succ_cache: dict[tuple[int, int, str], list] = {}
        self._rl_cum: list[float] | None = None
        if cfg.collision_T is None:
            d = np.diff(np.append(self.checkpoint_s, self.track_length + self.checkpoint_s[0]))
            v = np.maximum(self.raceline_speed, cfg.extrapolation_speed_min)
            self.collision_T = float(np.median(d / v))
        else:
            self.collision_T = float(cfg.collision_T)
        self.collision_window = cfg.collision_m * self.collision_T

    # ---------------------------------------------------------------- grid
    def _read_grid(self, grid: LaneGridLike) -> None:
        def arr(name: str, dtype=float) -> np.ndarray:
            if not hasattr(grid, name):
                raise ConfigError(f"lane grid has no field {name!r}")
            return np.asarray(getattr(grid, name), dtype=dtype)

        s = arr("checkpoint_s")
        off = arr("lane_offsets")
        xy = arr("lane_xy")
        opt = arr("optimal_lane", int)
        v_rl = arr("raceline_speed")
        straight = arr("is_straight", bool)
        length = float(getattr(grid, "track_length", float("nan")))
        if s.ndim != 1 or s.size < 3:
            raise ConfigError(f"lane grid: checkpoint_s must be (K,) with K >= 3, got {s.shape}")
        K = s.size
        if off.ndim != 2 or off.shape[0] != K or off.shape[1] < 1:
            raise ConfigError(f"lane grid: lane_offsets must be (K={K}, L), got {off.shape}")
        L = off.shape[1]
        if xy.shape != (K, L, 2):
            raise ConfigError(f"lane grid: lane_xy must be ({K}, {L}, 2), got {xy.shape}")
        for name, a in (("optimal_lane", opt), ("raceline_speed", v_rl), ("is_straight", straight)):
            if a.shape != (K,):
                raise ConfigError(f"lane grid: {name} must be ({K},), got {a.shape}")
        if not math.isfinite(length) or length <= 0:
            raise ConfigError(f"lane grid: track_length must be positive, got {length}")
        if np.any(np.diff(s) <= 0) or s[0] < 0 or s[-1] >= length:
            bad = int(np.argmax(np.diff(s) <= 0)) if np.any(np.diff(s) <= 0) else K - 1
            raise ConfigError(
                f"lane grid: checkpoint_s must increase within [0, {length}) "
                f"(problem at checkpoint {bad}, s = {s[bad]:.3f} m)"
            )
        if np.any((opt < 0) | (opt >= L)):
            bad = int(np.argmax((opt < 0) | (opt >= L)))
            raise ConfigError(
                f"lane grid: optimal_lane[{bad}] = {opt[bad]} outside [0, {L}) (s = {s[bad]:.3f} m)"
            )
        if not np.all(np.isfinite(xy)) or not np.all(np.isfinite(v_rl)) or np.any(v_rl <= 0):
            raise ConfigError("lane grid: lane_xy must be finite and raceline_speed positive")
        self.K, self.L = K, L
        self.checkpoint_s = s
        self.track_length = length
        self.lane_offsets = off
        self.lane_xy = xy
        self.optimal_lane = opt
        self.raceline_speed = v_rl
        self.is_straight = straight
        nxt = (np.arange(K) + 1) % K
        # Distances and lateral moves between (k, l) and (k + 1, l2).
        self.dist = np.linalg.norm(xy[nxt][:, None, :, :] - xy[:, :, None, :], axis=-1)  # (K,L,L)
        self.dlat = np.abs(off[nxt][:, None, :] - off[:, :, None])  # (K, L, L)
        seg = np.diff(np.append(s, s[0] + length))
        if np.any(self.dist <= 0):
            raise ConfigError("lane grid: two consecutive lane centres coincide")
        self.segment_length = seg
        kappa = getattr(grid, "kappa", None)
        if kappa is not None:
            kc = np.asarray(kappa, dtype=float).reshape(K)
            denom = np.maximum(1.0 - kc[:, None] * off, 1e-3)
            self.lane_kappa = np.abs(kc[:, None] / denom)
        else:
            prv = (np.arange(K) - 1) % K
            a, b, c = xy[prv], xy, xy[nxt]
            ab = np.linalg.norm(b - a, axis=-1)
            bc = np.linalg.norm(c - b, axis=-1)
            ca = np.linalg.norm(a - c, axis=-1)
            cross = np.abs((b - a)[..., 0] * (c - a)[..., 1] - (b - a)[..., 1] * (c - a)[..., 0])
            self.lane_kappa = 2.0 * cross / np.maximum(ab * bc * ca, 1e-12)
        self._opt = opt.tolist()
        self._straight = straight.tolist()
        self._straight_seg = (straight & straight[nxt]).tolist()

    # ---------------------------------------------------------------- helpers
    def S(self, k: int) -> float:
        """Unwrapped arc length of (unwrapped) checkpoint ``k``."""
        lap, kk = divmod(int(k), self.K)
        return lap * self.track_length + float(self.checkpoint_s[kk])

    def raceline_time(self, k_from: int, k_to: int) -> float:
        """Time from checkpoint ``k_from`` to ``k_to`` at racing-line speed (negative backwards).

        Used to extrapolate a player's time to the horizon checkpoint: it depends on where the
        player is, not on its speed bin, so it adds no noise to the returns.
        """
        if self._rl_cum is None:
            v = np.maximum(self.raceline_speed, self.config.extrapolation_speed_min)
            nxt = np.roll(v, -1)
            step = self.segment_length / (0.5 * (v + nxt))
            self._rl_cum = np.concatenate([[0.0], np.cumsum(step)]).tolist()
        K = self.K
        rl_cum = self._rl_cum
        lap_t = rl_cum[K]

        def cum(k: int) -> float:
            lap, kk = divmod(int(k), K)
            return lap * lap_t + rl_cum[kk]

        return cum(k_to) - cum(k_from)

    def speed_bin(self, v: float) -> int:
        """The speed bin containing speed ``v`` (clipped to the bins)."""
        return int(min(self.n_speed_bins - 1, max(0, math.floor(v / self.bin_width))))

    def wear_bin(self, wear: float) -> int:
        """The wear bin of tire wear ``wear`` (the last bin is open-ended)."""
        return int(
            min(self.config.n_wear_bins - 1, max(0, math.floor(wear / self.config.wear_bin_width)))
        )

    def grip(self, wear_bin: int) -> float:
        """Grip factor of a wear bin (scales ``a_lat``)."""
        return max(0.05, 1.0 - self.config.grip_loss_per_wear_bin * wear_bin)

    # ---------------------------------------------------------------- tables
    def tables(self, player: int, wear_bin: int = 0) -> _Tables:
        """The transition tables of ``player`` (0 ego, 1 opponent) at a grip level."""
        key = (0 if self.limits[1] == self.limits[0] else player, wear_bin)
        tab = self._tables.get(key)
        if tab is None:
            tab = self._build_tables(self.limits[key[0]], self.grip(wear_bin))
            self._tables[key] = tab
        return tab

    def _build_tables(self, lim: PlannerLimits, grip: float) -> _Tables:
        cfg = self.config
        K, L, B = self.K, self.L, self.n_speed_bins
        a_lat = grip * lim.a_lat
        with np.errstate(divide="ignore"):
            cap = np.sqrt(a_lat / np.maximum(self.lane_kappa, cfg.min_curvature))
        cap = np.minimum(cap, lim.v_max)
        if cfg.raceline_speed_slack is not None:
            rl = self.raceline_speed * (1.0 + cfg.raceline_speed_slack) * math.sqrt(grip)
            cap = np.minimum(cap, rl[:, None])
        cap_ok = self.bin_mid[None, None, :] <= cap[:, :, None] + 1e-9  # (K, L, B)
        # An over-speed state must still have a slowest bin to fall back on.
        cap_ok[:, :, 0] = True
        nxt = (np.arange(K) + 1) % K
        d = self.dist[:, :, :, None, None]  # (K, L, L, 1, 1)
        lo, hi, mid = self.bin_lo, self.bin_hi, self.bin_mid
        lo_b = lo[None, None, None, :, None]
        hi_b = hi[None, None, None, :, None]
        lo_b2 = lo[None, None, None, None, :]
        hi_b2 = hi[None, None, None, None, :]
        # "All states of the bin reach the next bin" (the paper's rule): the slowest speed of
        # bin b can accelerate to at least the bottom of b2, the fastest can brake to the top.
        up = np.sqrt(lo_b**2 + 2.0 * lim.a_accel * d) >= lo_b2 - 1e-9
        down = np.sqrt(np.maximum(hi_b**2 - 2.0 * lim.a_brake * d, 0.0)) <= hi_b2 + 1e-9
        vavg = 0.5 * (mid[:, None] + mid[None, :])  # (B, B)
        dt = d / vavg[None, None, None, :, :]  # (K, L, L, B, B)
        tan_max = math.tan(math.radians(cfg.max_lane_change_angle_deg))
        lat_ok = (self.dlat <= tan_max * self.dist + 1e-9)[:, :, :, None, None]
        li = np.arange(L)
        reach = np.abs(li[:, None] - li[None, :]) <= lim.max_lane_change  # (L, L)
        trans5 = up & down & lat_ok & reach[None, :, :, None, None]
        trans5 &= cap_ok[nxt][:, None, :, None, :]
        trans = np.transpose(trans5, (0, 1, 3, 2, 4))  # (K, L, B, L2, B2)
        kap = np.maximum(self.lane_kappa[:, :, None], self.lane_kappa[nxt][:, None, :])
        a_y = vavg[None, None, None] ** 2 * kap[:, :, :, None, None]
        dwear = cfg.wear_rate * d * (a_y / a_lat) ** 2
        # Viability: a state is kept if it respects its cap and has a viable successor
        # (backward sweeps around the loop until nothing changes).
        viable = cap_ok.copy()
        for _ in range(4 * K * B):
            changed = False
            for k in range(K - 1, -1, -1):
                new = cap_ok[k] & np.any(trans[k] & viable[nxt[k]][None, None], axis=(2, 3))
                if not np.array_equal(new, viable[k]):
                    viable[k] = new
                    changed = True
            if not changed:
                break
        if not viable.any():
            raise ConfigError("planner: no feasible lap exists under these car limits and bins")
        return _Tables(trans=trans, viable=viable, dt=dt, dwear=dwear, cap=cap)

    def moves(self, player: int, wear_bin: int, k: int, lane: int, b: int, order: str) -> list:
        """Feasible moves from ``(k, lane, b)``, best first for objective ``order``.

        A move is ``(lane2, bin2, dt, dwear, lane_cost, straight_change)``; it leads to a viable
        state when one exists, otherwise to the slowest reachable bins (hard braking).
        """
        tab = self.tables(player, wear_bin)
        kk = k % self.K
        key = (kk * self.L + lane) * self.n_speed_bins + b
        cached = tab.lists.get((key, order))
        if cached is not None:
            return cached
        K, B = self.K, self.n_speed_bins
        k2 = (kk + 1) % K
        ok = tab.trans[kk, lane, b] & tab.viable[k2]
        if not ok.any():
            ok = tab.trans[kk, lane, b].copy()
        if not ok.any():
            # Over speed everywhere: brake as hard as possible, keeping reachable lanes.
            ok = np.zeros((self.L, B), dtype=bool)
            lim = self.limits[player]
            for l2 in range(
                max(0, lane - lim.max_lane_change), min(self.L, lane + lim.max_lane_change + 1)
            ):
                d = self.dist[kk, lane, l2]
                v2 = math.sqrt(max(self.bin_hi[b] ** 2 - 2.0 * lim.a_brake * d, 0.0))
                ok[l2, self.speed_bin(v2)] = True
        o2 = self._opt[k2]
        straight = self._straight_seg[kk]
        out = []
        for l2, b2 in zip(*np.nonzero(ok)):
            l2, b2 = int(l2), int(b2)
            dt = float(tab.dt[kk, lane, l2, b, b2])
            out.append(
                (
                    l2,
                    b2,
                    dt,
                    float(tab.dwear[kk, lane, l2, b, b2]),
                    float((o2 - l2) ** 2),
                    1 if (straight and l2 != lane) else 0,
                )
            )
        if order == "raceline":
            out.sort(key=lambda m: (abs(m[0] - o2), -m[1], abs(m[0] - lane)))
        else:
            out.sort(key=lambda m: (m[2], abs(m[0] - lane), -m[1]))
        tab.lists[(key, order)] = out
        return out

    def successor_cache(self, player: int, wear_bin: int, order: str) -> list:
        """The flat lazily-filled list of move lists shared by every match of this game.

        Index ``((k mod K) * L + lane) * B + b``; ``None`` until :meth:`moves` fills it.
        """
        key = (0 if self.limits[1] == self.limits[0] else player, wear_bin, order)
        cache = self._succ_cache.get(key)
        if cache is None:
            cache = [None] * (self.K * self.L * self.n_speed_bins)
            self._succ_cache[key] = cache
        return cache

    def feasible(self, player: int, k: int, lane: int, b: int, lane2: int, b2: int) -> bool:
        """Whether the step ``(k, lane, b) -> (k + 1, lane2, b2)`` obeys the car's limits."""
        tab = self.tables(player, 0)
        return bool(tab.trans[k % self.K, lane, b, lane2, b2])

    # ---------------------------------------------------------------- plans
    def constant_plan(self, state: PlayerState, n: int) -> list[PlayerState]:
        """A prediction that keeps ``state``'s lane and speed bin for ``n`` checkpoints."""
        v = max(self._mid[state.speed_bin], self.config.extrapolation_speed_min)
        out = [state]
        t = state.time
        for i in range(n):
            k = state.k + i
            t += float(self.dist[k % self.K, state.lane, state.lane]) / v
            out.append(PlayerState(k + 1, state.lane, state.speed_bin, t, state.wear))
        return out

    def match(
        self,
        ego: PlayerState,
        opponent: PlayerState | None = None,
        depth: int = 10,
        opponent_plan: Sequence[PlayerState] | None = None,
    ) -> Match:
        """One planning problem: the ego plays ``depth`` checkpoints from ``ego``.

        The opponent follows ``config.opponent_model``; ``fixed`` needs ``opponent_plan``
        (consecutive checkpoints), ``constant`` builds one from ``opponent``.
        """
        return Match(self, ego, opponent, depth, opponent_plan)

    def collision_violations(
        self, a: Sequence[PlayerState], b: Sequence[PlayerState], skip_first: bool = True
    ) -> list[tuple[PlayerState, PlayerState]]:
        """Pairs of states of two trajectories that break the collision rule.

        Same ``(checkpoint, lane)`` within the window ``m * T``, or an overtake inside a lane
        (same lane at ``k`` and ``k + 1`` with the order of the times swapped). The root states
        (the first of each list) are skipped by default: the planner cannot change them.
        """
        w = self.collision_window
        ia = {s.k: s for s in (a[1:] if skip_first else a)}
        ib = {s.k: s for s in (b[1:] if skip_first else b)}
        fa = {s.k: s for s in a}
        fb = {s.k: s for s in b}
        out = []
        for k, sa in ia.items():
            sb = ib.get(k)
            if sb is not None and sa.lane == sb.lane and abs(sa.time - sb.time) < w - 1e-12:
                out.append((sa, sb))
                continue
            pa, pb, sb2 = fa.get(k - 1), fb.get(k - 1), fb.get(k)
            if pa is not None and pb is not None and sb2 is not None:
                if pa.lane == pb.lane and sa.lane == sb2.lane:
                    if (pa.time - pb.time) * (sa.time - sb2.time) < 0:
                        out.append((sa, sb2))
        return out


