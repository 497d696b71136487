"""The rules of the discrete racing game: the car's limits, the objectives, the configuration.

See :mod:`mjrace.planner.game` for the game these parametrise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mjrace.errors import ConfigError, UnknownNameError

OBJECTIVES = ("raceline", "min_time")
"""Names of the planner objectives: ours (distance to the optimal lane) and Thakkar et al.'s."""

OPPONENT_MODELS = ("optimal", "greedy", "constant", "fixed", "none")
"""How the opponent moves inside the search (see :class:`GameConfig.opponent_model`)."""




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
    lane_rule_range_m: float | None = None
    """The race's lane-change rule as a rule of the game: with the other player within this
    distance along the track, a move that changes lane over a straight segment (the grid's
    ``is_straight``) is not legal (unless every legal move changes lane). ``None``: only the
    ``straight_change`` cost of the objective. :func:`~mjrace.control.targets.build_planner`
    sets it, and the straights, from the race's :class:`~mjrace.sim.race.RaceConfig`."""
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
        if self.lane_rule_range_m is not None and not self.lane_rule_range_m >= 0:
            raise ConfigError(f"GameConfig.lane_rule_range_m must be >= 0 or None, got {self.lane_rule_range_m}")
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


