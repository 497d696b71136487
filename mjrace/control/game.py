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

Layout: :class:`Game` holds the tables; :meth:`Game.match` makes a :class:`Match`, one planning
problem from a root position with a horizon, which is what :mod:`mjrace.control.mcts` searches.

Conventions: lane index 0 is the rightmost lane (most negative offset ``e``; ``e > 0`` is left);
checkpoint indices are unwrapped (they count laps: ``k`` and ``k + K`` are the same place one
lap apart); times are seconds of race time.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from mjrace.errors import ConfigError, UnknownNameError

OBJECTIVES = ("raceline", "min_time")
"""Names of the planner objectives: ours (distance to the optimal lane) and Thakkar et al.'s."""

OPPONENT_MODELS = ("optimal", "greedy", "constant", "fixed", "none")
"""How the opponent moves inside the search (see :class:`GameConfig.opponent_model`)."""


# --------------------------------------------------------------------------------------------
# Inputs


@runtime_checkable
class LaneGridLike(Protocol):
    """What the game needs from a lane grid (``mjrace.raceline.lanes.LaneGrid`` has these).

    ``K`` checkpoints on a closed loop, ``L`` lanes per checkpoint.
    """

    checkpoint_s: np.ndarray
    """(K,) arc length of each checkpoint along the centerline, increasing, in [0, length)."""
    track_length: float
    """Length of the closed centerline (m)."""
    lane_offsets: np.ndarray
    """(K, L) lateral offsets of the lane centres (m, e > 0 left), increasing along L."""
    lane_edges: np.ndarray
    """(K, L + 1) lateral offsets of the lane boundaries (m)."""
    lane_xy: np.ndarray
    """(K, L, 2) world position of each lane centre at each checkpoint (m)."""
    optimal_lane: np.ndarray
    """(K,) index of the lane the racing line crosses each checkpoint in."""
    raceline_speed: np.ndarray
    """(K,) racing-line speed at each checkpoint (m/s)."""
    is_straight: np.ndarray
    """(K,) True where the track is straight at the checkpoint."""


@dataclass
class ArrayLaneGrid:
    """A plain-array lane grid (for tests, benchmarks, or a grid built by hand).

    Attributes mirror :class:`LaneGridLike`; ``kappa`` (centerline curvature at each
    checkpoint, 1/m, + left) is optional: when given, lane curvature is ``kappa / (1 - kappa e)``;
    otherwise the game estimates it from ``lane_xy`` (circle through three neighbours).
    """

    checkpoint_s: np.ndarray
    track_length: float
    lane_offsets: np.ndarray
    lane_edges: np.ndarray
    lane_xy: np.ndarray
    optimal_lane: np.ndarray
    raceline_speed: np.ndarray
    is_straight: np.ndarray
    kappa: np.ndarray | None = None


def oval_lane_grid(
    length: float = 200.0,
    radius: float = 20.0,
    n_checkpoints: int = 40,
    n_lanes: int = 5,
    width: float = 10.0,
    a_lat: float = 15.0,
    v_max: float = 20.0,
) -> ArrayLaneGrid:
    """A synthetic counter-clockwise oval (two straights, two half circles) with its lanes.

    The optimal lane is a hand-made racing line: the outermost lane (0, right) on the straights,
    moving to the innermost lane (``L - 1``) at the apex of each half circle, one lane per
    checkpoint at most; the racing-line speed is ``sqrt(a_lat / kappa)`` on that path, capped
    at ``v_max``. Meant for tests and benchmarks, where it stands in for a real track's grid.
    """
    straight = 0.5 * (length - 2.0 * math.pi * radius)
    if straight <= 0.0:
        raise ConfigError(f"oval: length {length} m too short for radius {radius} m")
    K, L = int(n_checkpoints), int(n_lanes)
    s = np.arange(K) * (length / K)
    # Centerline: straight along +x from (0, -R), half circle around (straight, 0), back along -x.
    xy = np.zeros((K, 2))
    tan = np.zeros((K, 2))
    kappa = np.zeros(K)
    phase = np.zeros(K)  # 0 on straights, angle into the half circle in [0, pi] on arcs
    bounds = [straight, straight + math.pi * radius, 2 * straight + math.pi * radius]
    for i, si in enumerate(s):
        if si < bounds[0]:
            xy[i] = (si, -radius)
            tan[i] = (1.0, 0.0)
        elif si < bounds[1]:
            a = (si - bounds[0]) / radius
            xy[i] = (straight + radius * math.sin(a), -radius * math.cos(a))
            tan[i] = (math.cos(a), math.sin(a))
            kappa[i] = 1.0 / radius
            phase[i] = a
        elif si < bounds[2]:
            xy[i] = (straight - (si - bounds[1]), radius)
            tan[i] = (-1.0, 0.0)
        else:
            a = (si - bounds[2]) / radius
            xy[i] = (-radius * math.sin(a), radius * math.cos(a))
            tan[i] = (-math.cos(a), -math.sin(a))
            kappa[i] = 1.0 / radius
            phase[i] = a
    normal = np.stack([-tan[:, 1], tan[:, 0]], axis=1)  # left of travel
    edges1 = np.linspace(-0.5 * width, 0.5 * width, L + 1)
    offsets1 = 0.5 * (edges1[:-1] + edges1[1:])
    offsets = np.tile(offsets1, (K, 1))
    edges = np.tile(edges1, (K, 1))
    lane_xy = xy[:, None, :] + offsets[:, :, None] * normal[:, None, :]
    # Racing line: outermost lane on straights, innermost at the apex (sin profile on arcs).
    target = np.where(kappa > 0, (L - 1) * np.sin(phase), 0.0)
    opt = np.rint(target).astype(int)
    for _ in range(2 * K):  # limit the rate to one lane per checkpoint (forward and back)
        for i in range(K):
            j = (i + 1) % K
            if opt[j] > opt[i] + 1:
                opt[j] = opt[i] + 1
            if opt[i] > opt[j] + 1:
                opt[i] = opt[j] + 1
    e_opt = offsets1[opt]
    kap_lane = np.where(kappa > 0, kappa / np.maximum(1.0 - kappa * e_opt, 1e-6), 0.0)
    with np.errstate(divide="ignore"):
        v = np.where(kap_lane > 0, np.sqrt(a_lat / np.maximum(kap_lane, 1e-12)), v_max)
    v = np.minimum(v, v_max)
    return ArrayLaneGrid(
        checkpoint_s=s,
        track_length=float(length),
        lane_offsets=offsets,
        lane_edges=edges,
        lane_xy=lane_xy,
        optimal_lane=opt,
        raceline_speed=v,
        is_straight=kappa == 0.0,
        kappa=kappa,
    )


@dataclass(frozen=True)
class PlannerLimits:
    """The car's limits as the discrete game sees them (constant accelerations, a point mass).

    Build them from a car with :meth:`from_car`.
    """

    a_accel: float = 8.0
    """Largest forward acceleration (m/s^2)."""
    a_brake: float = 12.0
    """Largest braking deceleration (m/s^2, positive)."""
    a_lat: float = 15.0
    """Largest lateral acceleration on fresh tires (m/s^2); caps corner speed sqrt(a_lat/kappa)."""
    v_max: float = 20.0
    """Top speed (m/s)."""
    max_lane_change: int = 1
    """Most lanes a car may move across in one checkpoint step."""

    def __post_init__(self) -> None:
        for name in ("a_accel", "a_brake", "a_lat", "v_max"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ConfigError(f"PlannerLimits.{name} must be a positive number, got {v!r}")
        if int(self.max_lane_change) != self.max_lane_change or self.max_lane_change < 0:
            raise ConfigError(
                f"PlannerLimits.max_lane_change must be an integer >= 0, got {self.max_lane_change!r}"
            )

    @classmethod
    def from_car(
        cls,
        params: Any,
        max_lane_change: int = 1,
        grip_fraction: float = 1.0,
        n_speed_samples: int = 32,
    ) -> PlannerLimits:
        """Limits of a car from its eq. 2 parameters (fields read with ``getattr``).

        Reads ``m, D_f, D_r, C_m1, C_m2, C_roll, C_d, v_max``. The drive force at full throttle
        is ``(C_m1 - C_m2 v) - C_roll - C_d v^2``; the game uses one constant acceleration, the
        mean of that force over ``[0, v_max]`` divided by ``m``, capped by rear-axle grip
        ``D_r / m`` (rear-wheel drive). Braking (throttle -1) is ``C_m1 - C_m2 v + C_roll +
        C_d v^2`` averaged the same way, capped by ``D_r / m`` as well (the motor brakes the rear
        axle). Lateral: ``grip_fraction * (D_f + D_r) / m`` (peak axle forces, both axles).
        Without ``v_max`` the top speed is where the full-throttle drive force reaches zero.
        Missing fields fall back to the defaults of this class.
        """
        d = cls()
        m = float(getattr(params, "m", 0.0) or 0.0)
        if m <= 0.0:
            raise ConfigError("PlannerLimits.from_car: car parameters need a positive mass 'm'")
        D_f = getattr(params, "D_f", None)
        D_r = getattr(params, "D_r", None)
        C_m1 = getattr(params, "C_m1", None)
        C_m2 = float(getattr(params, "C_m2", 0.0) or 0.0)
        C_roll = float(getattr(params, "C_roll", 0.0) or 0.0)
        C_d = float(getattr(params, "C_d", 0.0) or 0.0)
        v_max = getattr(params, "v_max", None)
        if v_max is None and C_m1 is not None:
            # Terminal speed: C_m1 - C_roll - C_m2 v - C_d v^2 = 0.
            c0 = float(C_m1) - C_roll
            if C_d > 0:
                v_max = (-C_m2 + math.sqrt(C_m2 * C_m2 + 4 * C_d * c0)) / (2 * C_d)
            elif C_m2 > 0:
                v_max = c0 / C_m2
        v_max = float(v_max) if v_max else d.v_max
        a_lat = d.a_lat
        if D_f is not None and D_r is not None:
            a_lat = grip_fraction * (float(D_f) + float(D_r)) / m
        traction = float(D_r) / m if D_r is not None else math.inf
        a_accel, a_brake = d.a_accel, d.a_brake
        if C_m1 is not None:
            v = np.linspace(0.0, v_max, n_speed_samples)
            drive = (float(C_m1) - C_m2 * v) - C_roll - C_d * v * v
            brake = (float(C_m1) - C_m2 * v) + C_roll + C_d * v * v
            a_accel = float(np.mean(np.maximum(drive, 0.0))) / m
            a_brake = float(np.mean(np.maximum(brake, 0.0))) / m
        a_accel = min(a_accel, traction)
        a_brake = min(a_brake, traction)
        if a_accel <= 0:
            raise ConfigError("PlannerLimits.from_car: the car cannot accelerate (check C_m1)")
        return cls(
            a_accel=a_accel,
            a_brake=a_brake,
            a_lat=a_lat,
            v_max=v_max,
            max_lane_change=int(max_lane_change),
        )


@dataclass(frozen=True)
class ObjectiveWeights:
    """Weights of one player's cost; the MCTS maximises ``-cost`` (see docs/planner.md).

    ``cost = lane * sum (o_k - lane_k)^2 + time * (t_self(k_H) - t_other(k_H))
    + straight_change * (lane changes on straights) + wear * (tire wear gained)``.
    """

    lane: float
    """Weight of the squared lane distance to the optimal lane, per checkpoint."""
    time: float
    """Weight of the time to the horizon checkpoint minus the other player's (per second)."""
    straight_change: float
    """Cost of one lane change on a straight (both ends of the step on a straight)."""
    wear: float = 0.0
    """Cost per unit of tire wear gained over the plan."""


def _default_raceline() -> ObjectiveWeights:
    return ObjectiveWeights(lane=1.0, time=20.0, straight_change=2.0)


def _default_min_time() -> ObjectiveWeights:
    return ObjectiveWeights(lane=0.0, time=20.0, straight_change=2.0)


@dataclass
class GameConfig:
    """Everything that shapes the discrete game (bins, rules, costs, the opponent model)."""

    n_speed_bins: int = 10
    """Speed bins of equal width over ``[0, v_bins_max]``; a bin's target speed is its mid."""
    v_bins_max: float | None = None
    """Top of the speed bins (m/s); ``None``: the larger ``v_max`` of the two cars."""
    objective: str = "raceline"
    """The ego's objective: ``raceline`` (ours) or ``min_time`` (Thakkar et al.)."""
    opponent_objective: str | None = None
    """The opponent's objective in the ``optimal`` model; ``None``: same as the ego's."""
    opponent_model: str = "optimal"
    """How the opponent moves in the search: ``optimal`` (its own decision nodes in the tree,
    maximising its own objective, as the paper assumes), ``greedy`` (the default policy:
    optimal lane and fastest feasible speed, deterministic), ``constant`` (keeps its lane and
    speed bin: a fixed prediction), ``fixed`` (a plan given by the caller) or ``none``."""
    raceline: ObjectiveWeights = field(default_factory=_default_raceline)
    """Weights of the ``raceline`` objective (ours: lane distance, plus time so it stays fast)."""
    min_time: ObjectiveWeights = field(default_factory=_default_min_time)
    """Weights of the ``min_time`` objective (Thakkar et al.: time relative to the opponent)."""
    collision_m: float = 1.0
    """m of the collision rule: forbidden within ``m * T`` seconds."""
    collision_T: float | None = None
    """T of the collision rule (s); ``None``: the median time of one checkpoint step on the
    racing line (the game's time step)."""
    max_lane_change_angle_deg: float = 25.0
    """Steepest lane change: a step that moves ``de`` sideways over a distance ``d`` needs
    ``de <= d tan(angle)``. (An S-curve inside one step, ``4 de / dt^2 <= a_lat``, forbids any
    lane change at racing speed on checkpoints a few metres apart, although a car drifts
    across lanes at a steady heading angle over several steps; see docs/planner.md.)"""
    raceline_speed_slack: float | None = 0.1
    """Speeds are capped at ``raceline_speed * (1 + slack)`` in every lane (on top of the lane's
    own curvature limit); ``None`` disables this cap."""
    min_curvature: float = 1e-6
    """Curvatures below this (1/m) count as straight for the speed cap."""
    wear_rate: float = 1e-3
    """Tire wear gained per metre at full lateral acceleration (grows with (a_y / a_lat)^2)."""
    wear_bin_width: float = 0.5
    """Width of a tire-wear bin (wear units)."""
    n_wear_bins: int = 3
    """Number of wear bins; the last one is open-ended."""
    grip_loss_per_wear_bin: float = 0.03
    """Grip lost per wear bin: ``a_lat`` is scaled by ``1 - loss * bin`` for the whole plan."""
    dead_end_cost: float = 100.0
    """Cost added to a player left with no legal move (blocked or unable to brake in time)."""
    extrapolation_speed_min: float = 1.0
    """Lowest speed (m/s) used to extrapolate a player's time to the horizon checkpoint."""

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise UnknownNameError(
                f"unknown planner objective {self.objective!r}; valid: {', '.join(OBJECTIVES)}"
            )
        if self.opponent_objective is not None and self.opponent_objective not in OBJECTIVES:
            raise UnknownNameError(
                f"unknown opponent objective {self.opponent_objective!r}; "
                f"valid: {', '.join(OBJECTIVES)}"
            )
        if self.opponent_model not in OPPONENT_MODELS:
            raise UnknownNameError(
                f"unknown opponent model {self.opponent_model!r}; valid: "
                f"{', '.join(OPPONENT_MODELS)}"
            )
        if self.n_speed_bins < 2:
            raise ConfigError(f"GameConfig.n_speed_bins must be >= 2, got {self.n_speed_bins}")
        if self.n_wear_bins < 1:
            raise ConfigError(f"GameConfig.n_wear_bins must be >= 1, got {self.n_wear_bins}")
        if self.collision_m < 0:
            raise ConfigError(f"GameConfig.collision_m must be >= 0, got {self.collision_m}")
        if self.collision_T is not None and self.collision_T < 0:
            raise ConfigError(f"GameConfig.collision_T must be >= 0, got {self.collision_T}")
        if not 0 < self.max_lane_change_angle_deg < 90:
            raise ConfigError("GameConfig.max_lane_change_angle_deg must be in (0, 90)")

    def weights(self, name: str) -> ObjectiveWeights:
        """The weights of the objective called ``name``."""
        if name == "raceline":
            return self.raceline
        if name == "min_time":
            return self.min_time
        raise UnknownNameError(
            f"unknown planner objective {name!r}; valid: {', '.join(OBJECTIVES)}"
        )


# --------------------------------------------------------------------------------------------
# States


@dataclass(frozen=True)
class PlayerState:
    """One player's discrete state (the input of :meth:`Game.match`, the output of a plan)."""

    k: int
    """Checkpoint index, unwrapped (lap * K + index)."""
    lane: int
    """Lane index (0 = rightmost)."""
    speed_bin: int
    """Speed bin index."""
    time: float
    """Race time at the checkpoint (s)."""
    wear: float = 0.0
    """Tire wear (wear units; see GameConfig.wear_rate)."""


# A player inside a match is a plain tuple (fast to build); field positions:
_K, _LANE, _B, _T, _WEAR, _LCOST, _NSTR, _HIST, _K0, _DONE, _STUCK = range(11)
# hist: tuple of (lane, time, speed_bin, wear), entry i at checkpoint k0 + i.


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


class Match:
    """One planning problem: tables of a :class:`Game`, a root position and a horizon.

    Implements what :mod:`mjrace.control.mcts` needs: :meth:`mover`, :meth:`legal_moves`,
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
