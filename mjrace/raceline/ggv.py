"""The g-g-v diagram: how hard a car can accelerate, brake and corner at a given speed.

The speed profile (:mod:`mjrace.raceline.speed_profile`) only needs four functions of the speed
``v``: the lateral limit ``a_lat_max(v)``, the longitudinal limits ``a_long_accel(v)`` (forward,
> 0) and ``a_long_brake(v)`` (deceleration, given as a positive number), and the top speed. The
limits combine as an ellipse: with lateral acceleration ``a_y`` in use, the longitudinal limit
shrinks to ``a_x,max * sqrt(1 - (a_y / a_lat_max)^2)``.

The curves are stored tabulated on a speed grid so that evaluating them in the (scalar) forward
and backward passes is a cheap interpolation, and so that a g-g-v from a car and an explicit one
behave alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mjrace.errors import CarConfigError, ConfigError


@dataclass(frozen=True)
class GGVFromCarConfig:
    """How a car's parameters become a g-g-v diagram.

    Attributes:
        n_grid: number of speed samples of the tabulated curves.
        brake_uses_all_tires: if True the braking limit is capped by the peak force of both axles
            ``(D_f + D_r) / m`` (a car with brakes on all wheels); if False by the rear axle only
            (the paper's model brakes through the rear drivetrain force ``F_rx`` with ``d = -1``).
        min_accel_mps2: floor of the forward acceleration limit below top speed, so that the
            forward pass can always make progress up to ``v_max`` (m/s^2).
        lat_fraction: share of the tires' peak lateral force ``(D_f + D_r) / m`` the speed
            profile plans to use in a corner. Eq. 2's steady-state cornering limit is that peak
            sum (solved for the `formula` car at 20-60 m/s: 11.70-11.80 against 11.77 m/s^2),
            where both axles sit at their Pacejka peak: a corner taken there leaves the tracker
            no lateral force to correct with, the rear passes its peak and the car spins. With
            1.0, `lqr` and `mcts-lqr` alone spun off in Austin's esses (radius 120 m at 38 m/s,
            6 wall contacts in 2 laps, `formula`) and touched the wall of gen-cw-steep-2043
            (`h2h`); with 0.97 or 0.95 neither has a contact and the best lap is 1.02-1.03 x
            the (slower) estimate. 0.95 costs 1.4 % of the estimated lap time on Austin.
    """

    n_grid: int = 64
    brake_uses_all_tires: bool = False
    min_accel_mps2: float = 1e-3
    lat_fraction: float = 0.95

    def __post_init__(self) -> None:
        if not (0.0 < self.lat_fraction <= 1.0):
            raise ConfigError(f"GGVFromCarConfig.lat_fraction must be in (0, 1], got {self.lat_fraction}")
        if self.n_grid < 2:
            raise ConfigError(f"GGVFromCarConfig.n_grid must be >= 2, got {self.n_grid}")


@dataclass(frozen=True)
class GGV:
    """A tabulated g-g-v diagram.

    Attributes:
        v_grid: increasing speeds (m/s) at which the limits are tabulated; outside the grid the
            end values are held.
        a_lat: lateral acceleration limit at each grid speed (m/s^2, > 0).
        a_accel: forward acceleration limit at each grid speed (m/s^2, >= 0).
        a_brake: deceleration limit at each grid speed (m/s^2, > 0, a positive number).
        v_max: top speed (m/s).
        source: where the diagram came from (``"flat"``, a car name, ...), for reports.
    """

    v_grid: np.ndarray
    a_lat: np.ndarray
    a_accel: np.ndarray
    a_brake: np.ndarray
    v_max: float
    source: str = field(default="explicit")

    def __post_init__(self) -> None:
        for name in ("v_grid", "a_lat", "a_accel", "a_brake"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.ndim != 1 or len(arr) != len(np.asarray(self.v_grid)) or len(arr) < 2:
                raise ConfigError(f"GGV.{name} must be a 1-D array as long as v_grid (>= 2)")
            if not np.all(np.isfinite(arr)):
                raise ConfigError(f"GGV.{name} must be finite")
            object.__setattr__(self, name, arr)
        if np.any(np.diff(self.v_grid) <= 0):
            raise ConfigError("GGV.v_grid must be strictly increasing")
        if np.any(self.a_lat <= 0) or np.any(self.a_brake <= 0) or np.any(self.a_accel < 0):
            raise ConfigError("GGV limits must be positive (a_lat, a_brake > 0, a_accel >= 0)")
        if not (np.isfinite(self.v_max) and self.v_max > 0):
            raise ConfigError(f"GGV.v_max must be positive and finite, got {self.v_max}")

    # ------------------------------------------------------------------ evaluation
    def a_lat_max(self, v: float | np.ndarray) -> np.ndarray:
        """Lateral acceleration limit at speed ``v`` (m/s^2)."""
        return np.interp(v, self.v_grid, self.a_lat)

    def a_long_accel(self, v: float | np.ndarray) -> np.ndarray:
        """Forward acceleration limit at speed ``v`` with no lateral load (m/s^2)."""
        return np.interp(v, self.v_grid, self.a_accel)

    def a_long_brake(self, v: float | np.ndarray) -> np.ndarray:
        """Deceleration limit (positive) at speed ``v`` with no lateral load (m/s^2)."""
        return np.interp(v, self.v_grid, self.a_brake)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def flat(
        cls, a_lat: float, a_long: float, v_max: float = 100.0, a_brake: float | None = None
    ) -> GGV:
        """A speed-independent g-g limit: a circle (``a_brake = a_long``) or an ellipse.

        Args:
            a_lat: lateral limit (m/s^2).
            a_long: forward acceleration limit (m/s^2).
            v_max: top speed (m/s).
            a_brake: deceleration limit (m/s^2); ``a_long`` when omitted.
        """
        a_b = a_long if a_brake is None else a_brake
        for name, val in (("a_lat", a_lat), ("a_long", a_long), ("a_brake", a_b)):
            if not (np.isfinite(val) and val > 0):
                raise ConfigError(f"g-g limit {name} must be positive, got {val}")
        grid = np.array([0.0, float(v_max)])
        return cls(
            grid,
            np.full(2, float(a_lat)),
            np.full(2, float(a_long)),
            np.full(2, float(a_b)),
            float(v_max),
            source=f"flat({a_lat:g},{a_long:g})",
        )

    @classmethod
    def from_car(cls, params: Any, config: GGVFromCarConfig | None = None) -> GGV:
        """The g-g-v of a car of the paper's model (eq. 2).

        * lateral: ``lat_fraction`` of the sum of the Pacejka peak forces over the mass,
          ``(D_f + D_r) / m``;
        * forward: the drivetrain force at full throttle less the resistances,
          ``F = C_m1 - C_m2 v - C_roll - C_d v^2``, capped by the rear (driven) tire peak ``D_r``;
        * braking: the drivetrain at ``d = -1`` plus the resistances,
          ``C_m1 - C_m2 v + C_roll + C_d v^2``, capped by the tire peak (see config);
        * top speed: the car's ``v_max`` or the speed where ``F`` reaches zero, whichever is lower.

        Args:
            params: an object with the fields of ``mjrace.vehicle`` ``CarParams`` (``m, D_f, D_r,
                C_m1, C_m2, C_roll, C_d, v_max``).
        """
        cfg = config or GGVFromCarConfig()
        name = getattr(params, "name", type(params).__name__)
        try:
            m = float(params.m)
            d_f, d_r = float(params.D_f), float(params.D_r)
            cm1, cm2 = float(params.C_m1), float(params.C_m2)
            c_roll, c_d = float(params.C_roll), float(params.C_d)
            v_cap = float(getattr(params, "v_max", np.inf) or np.inf)
        except AttributeError as exc:
            raise CarConfigError(f"car {name!r}: missing field for the g-g-v ({exc})") from exc
        if m <= 0 or d_f <= 0 or d_r <= 0 or cm1 <= 0:
            raise CarConfigError(f"car {name!r}: m, D_f, D_r and C_m1 must be positive")
        # Speed where the net forward force vanishes: C_d v^2 + C_m2 v - (C_m1 - C_roll) = 0.
        net0 = cm1 - c_roll
        if net0 <= 0:
            raise CarConfigError(f"car {name!r}: C_m1 <= C_roll, the car cannot move")
        if c_d > 0:
            v_zero = (-cm2 + np.sqrt(cm2 * cm2 + 4 * c_d * net0)) / (2 * c_d)
        elif cm2 > 0:
            v_zero = net0 / cm2
        else:
            v_zero = np.inf
        v_max = float(min(v_cap, v_zero))
        if not np.isfinite(v_max):
            raise CarConfigError(f"car {name!r}: no top speed (set v_max or C_m2/C_d)")
        v = np.linspace(0.0, v_max, cfg.n_grid)
        drive = (cm1 - cm2 * v - c_roll - c_d * v * v) / m
        accel = np.clip(drive, cfg.min_accel_mps2, d_r / m)
        tire_brake = (d_f + d_r) / m if cfg.brake_uses_all_tires else d_r / m
        brake = np.minimum((cm1 - cm2 * v + c_roll + c_d * v * v) / m, tire_brake)
        brake = np.maximum(brake, cfg.min_accel_mps2)
        lat = np.full_like(v, cfg.lat_fraction * (d_f + d_r) / m)
        return cls(v, lat, accel, brake, v_max, source=str(name))
