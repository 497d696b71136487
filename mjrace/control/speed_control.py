"""The speed loop and the slip guards shared by the tracking controllers (LQR, pure pursuit).

:class:`SpeedController` is a PI loop with drag and rolling feed-forward on the reference speed;
:class:`FrontSlipLimit` keeps the front tire's slip angle below its force peak;
:class:`RearSlipGuard` brakes when the rear tire nears its peak (the car would spin).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mjrace.control.frenet import fresh_hint, project_hinted
from mjrace.errors import ConfigError
from mjrace.vehicle.tire import curriculum_tire, peak_slip


@dataclass(frozen=True)
class SpeedControllerConfig:
    """Longitudinal PI controller on the reference speed.

    Attributes:
        kp: proportional gain, throttle per m/s of speed error.
        ki: integral gain, throttle per (m/s * s).
        integral_limit: clamp of the integral term's contribution to the throttle (anti-windup).
        feedforward: add the throttle that balances rolling resistance and drag at the reference
            speed (from ``C_m1, C_m2, C_roll, C_d``).
        preview_time: the reference speed is the minimum of the profile over the next
            ``preview_time * vx`` metres, so that braking starts before a corner, seconds.
        preview_samples: samples in that preview window.
        speed_factor: scale applied to the profile speed (below 1 leaves a safety margin).
        min_speed: floor of the reference speed so a car never stops on track, m/s.
    """

    kp: float = 0.5
    ki: float = 0.2
    integral_limit: float = 0.3
    feedforward: bool = True
    preview_time: float = 0.4
    preview_samples: int = 5
    speed_factor: float = 1.0
    min_speed: float = 2.0


class SpeedController:
    """PI speed loop with drag feed-forward and anti-windup, returning throttle ``d``."""

    def __init__(self, car, config: SpeedControllerConfig, dt: float):
        self.car = car
        self.config = config
        self.dt = dt
        self.integral = 0.0

    def reset(self) -> None:
        self.integral = 0.0

    def throttle(self, vx: float, v_ref: float) -> float:
        """Throttle in ``[-1, 1]`` driving ``vx`` towards ``v_ref``."""
        cfg = self.config
        err = v_ref - vx
        ff = 0.0
        if cfg.feedforward:
            car = self.car
            drive = float(car.C_m1) - float(car.C_m2) * max(v_ref, 0.0)
            if drive > 1e-6:
                ff = (float(car.C_roll) + float(car.C_d) * v_ref**2) / drive
        if cfg.ki > 0:
            self.integral += err * self.dt
            lim = cfg.integral_limit / cfg.ki
            self.integral = min(max(self.integral, -lim), lim)
        return float(np.clip(ff + cfg.kp * err + cfg.ki * self.integral, -1.0, 1.0))


class FrontSlipLimit:
    """Clamps a steering angle so that the front tire's slip angle stays within ``factor`` times
    the slip of its force peak (eq. 2's magic formula at ``tire_t_s``).

    Steering past the peak buys no lateral force, only yaw excitation that spins the car at
    speed; below ``min_speed`` (m/s) no limit applies (slip angles are ill-defined there). With
    the body slip at the front axle ``beta_f = atan((v_y + l_f omega) / v_x)``, the front slip is
    ``delta - beta_f``, so the allowed steering is ``beta_f +- factor * alpha_peak``.
    """

    def __init__(self, car, factor: float, min_speed: float, tire_t_s: float = 1.0) -> None:
        if factor < 0:
            raise ConfigError(f"slip limit factor must be >= 0, got {factor}")
        bf, cf, _ = curriculum_tire(car.B_f, car.C_f, car.D_f, tire_t_s)
        self.alpha = factor * peak_slip(bf, cf)
        self.enabled = factor > 0
        self.min_speed = float(min_speed)
        self.l_f = float(car.l_f)

    def clamp(self, delta: float, vx: float, vy: float, omega: float) -> float:
        """``delta`` (rad) limited as above."""
        if not self.enabled or vx <= self.min_speed:
            return delta
        beta_f = math.atan((vy + self.l_f * omega) / vx)
        return min(max(delta, beta_f - self.alpha), beta_f + self.alpha)


class RearSlipGuard:
    """Caps the throttle when the rear tire's slip angle nears the slip of its force peak.

    A speed profile planned at the tire's peak (the g-g-v of eq. 2) leaves the rear no reserve:
    at speed a small disturbance saturates it, the rear slides out and the car spins (seen on a
    full-size car at 28 m/s in a 66 m corner). Beyond ``guard`` times the peak slip
    ``tan(pi / 2C) / B`` (eq. 2 at ``tire_t_s``) the throttle is capped, falling linearly to
    ``-brake`` at the peak: slowing down lowers the lateral force a corner needs (``m v^2 kappa``)
    and, in eq. 2, braking through the drivetrain takes nothing from the rear's lateral force.
    Below ``min_speed`` (m/s) it does nothing; ``guard <= 0`` disables it.
    """

    def __init__(self, car, guard: float, brake: float, min_speed: float, tire_t_s: float = 1.0) -> None:
        if guard >= 1.0:
            raise ConfigError(f"rear slip guard must be < 1 (a fraction of the peak slip), got {guard}")
        if not 0.0 <= brake <= 1.0:
            raise ConfigError(f"rear slip guard brake must be in [0, 1], got {brake}")
        br, cr, _ = curriculum_tire(car.B_r, car.C_r, car.D_r, tire_t_s)
        self.alpha_peak = peak_slip(br, cr)
        self.enabled = guard > 0.0
        self.guard = float(guard)
        self.brake = float(brake)
        self.min_speed = float(min_speed)
        self.l_r = float(car.l_r)

    def cap(self, throttle: float, vx: float, vy: float, omega: float) -> float:
        """``throttle`` capped as above."""
        if not self.enabled or vx <= self.min_speed:
            return throttle
        ratio = abs(math.atan((omega * self.l_r - vy) / vx)) / self.alpha_peak
        if ratio <= self.guard:
            return throttle
        frac = min(1.0, (ratio - self.guard) / (1.0 - self.guard))
        cap = 1.0 - frac * (1.0 + self.brake)
        return min(throttle, cap)


def _speed_along(state, heading: float) -> float:
    """The velocity of a car (``state``: ``x, y, yaw, vx, vy, ...``, body-frame velocity) along
    the world direction ``heading``."""
    rel = float(state[2]) - heading
    return float(state[3]) * math.cos(rel) - float(state[4]) * math.sin(rel)


class CarFollowing:
    """Caps the speed request behind a slower car ahead in the own lane (no rear-ending).

    A tracker that only follows its reference drives into a car on it. Another car counts as
    ahead when it is in front within ``range_lengths`` car lengths plus ``time_headway_s`` of
    the own speed plus the distance it takes to brake to the leader's speed, and overlaps the
    own lane: its lateral offset in the own body frame is within ``lateral_widths`` car widths,
    or, given the track and the followed reference, its centerline offset is that close to the
    reference's offset where it is (it is on the path the car is about to drive: a car
    converging onto the racing line from 0.8 m beside it, where the leader drove, saw the leader
    beside its heading until a car length before the contact); a car less than a length ahead is
    alongside, the side-by-side guard's case, and counts only by the body-frame test.
    The speed request then falls linearly from the leader's own forward speed at the desired
    gap (``gap_lengths`` car lengths plus ``time_headway_s`` of speed) to 0 at
    ``min_gap_lengths`` car lengths, measured between the cars' centres, and is never more than
    the speed from which braking at ``brake_decel`` comes down to the leader's speed before the
    desired gap: a car closing at 7 m/s from 6 m back, with the rear tires alone to brake on,
    only began to brake inside the linear band and hit the leader. That braking distance
    assumes the leader keeps its speed; a leader whose speed along the track where it is, is
    at least ``racing_fraction`` of the followed profile's own speed there (``reference_speed``)
    is racing, not slow: it slows for the bend it is in and will leave it as fast as the
    follower, which brakes for that bend by its own profile anyway. Braking for it 500 m back
    (the reach at 54 m/s with the ``formula`` car's 3.1 m/s^2) cost ``mcts-lqr`` 1-2 s at the end
    of every straight behind a leader 3-6 s ahead, and 30 m behind one in a hairpin (its speed
    along the own heading 9 of its 17.5 m/s) it slowed to 12 m/s where the line is driven at 19.
    The linear band applies to every leader.
    ``time_headway_s <= 0`` disables it.
    """

    def __init__(self, car, time_headway_s: float, gap_lengths: float, min_gap_lengths: float,
                 range_lengths: float, lateral_widths: float, brake_decel: float = math.inf,
                 racing_fraction: float = math.inf) -> None:
        if min_gap_lengths >= gap_lengths:
            raise ConfigError(f"car following: min_gap_lengths ({min_gap_lengths}) must be below gap_lengths ({gap_lengths})")
        if not brake_decel > 0:
            raise ConfigError(f"car following: brake_decel must be > 0, got {brake_decel}")
        length, width = float(car.length), float(car.width)
        self.enabled = time_headway_s > 0
        self.headway = float(time_headway_s)
        self.gap = gap_lengths * length
        self.min_gap = min_gap_lengths * length
        self.range = range_lengths * length
        self.lateral = lateral_widths * width
        self.length = length
        self.brake = float(brake_decel)
        self.racing_fraction = float(racing_fraction)
        # the rivals' centerline arc lengths and the call that found them (a hint from an
        # earlier call than the last one is stale: a global search instead)
        self._hints: dict[int, tuple[float, int]] = {}
        self._calls = 0
        # the projections of this call, by car (the path test and the racing test both need
        # the leader's; a second projection from the first's result repeated the work)
        self._projected: dict[int, tuple[float, float]] = {}

    def _project(self, track, j: int, state) -> tuple[float, float]:
        """Car ``j``'s centerline ``(s, e)``, once per call, from its hint of the last call when
        there is one."""
        done = self._projected.get(j)
        if done is not None:
            return done
        s_j, e_j = project_hinted(track, float(state[0]), float(state[1]), float(state[2]),
                                  fresh_hint(self._hints.get(j), self._calls))
        self._hints[j] = (s_j, self._calls)
        self._projected[j] = (s_j, e_j)
        return s_j, e_j

    def _on_path(self, track, reference, reach: float, states, index: int, j: int) -> bool:
        """Whether car ``j`` is ahead of car ``index`` along the track, more than a car length
        and at most ``reach``, and within ``lateral`` of the reference's offset where it is."""
        s_own, _ = self._project(track, index, states[index])
        s_j, e_j = self._project(track, j, states[j])
        ds = (s_j - s_own) % float(track.length)
        return self.length < ds <= reach and abs(e_j - float(reference(np.array([s_j]))[0])) <= self.lateral

    def _racing(self, track, reference_speed, states, j: int) -> bool:
        """Whether leader ``j`` drives along the track at least ``racing_fraction`` of the
        reference's speed where it is (``False`` without a track and a reference speed)."""
        if reference_speed is None or track is None or not math.isfinite(self.racing_fraction):
            return False
        s_j, _ = self._project(track, j, states[j])
        v_along = _speed_along(states[j], float(track.heading(s_j)))
        return v_along >= self.racing_fraction * float(reference_speed(s_j))

    def cap(self, v_ref: float, states, index: int, track=None,
            reference: Callable[[np.ndarray], np.ndarray] | None = None,
            reference_speed: Callable[[float], float] | None = None) -> float:
        """``v_ref`` capped behind the nearest car ahead in the own lane (``states``: every car's
        ``x, y, yaw, vx, vy, omega``; ``track`` and ``reference``, the followed reference's
        centerline offsets at centerline arc lengths, to see a car on the path ahead too;
        ``reference_speed``, its profile's speed at a centerline arc length, to tell a racing
        leader from a slow one)."""
        if not self.enabled or len(states) < 2:
            return v_ref
        self._calls += 1
        self._projected = {}
        x, y, yaw, vx = (float(v) for v in states[index][:4])
        c, s = math.cos(yaw), math.sin(yaw)
        v_own = max(vx, 0.0)
        reach = self.range + self.headway * v_own
        if math.isfinite(self.brake):
            reach += v_own * v_own / (2.0 * self.brake)
        for j, other in enumerate(states):
            if j == index:
                continue
            dx, dy = float(other[0]) - x, float(other[1]) - y
            ahead, side = c * dx + s * dy, -s * dx + c * dy
            if ahead <= 0.0 or ahead > reach:
                continue
            if abs(side) > self.lateral and (reference is None or ahead <= self.length
                                             or not self._on_path(track, reference, reach, states, index, j)):
                continue  # beside (not a car length ahead: the side-by-side guard's), or off the path
            v_lead = max(_speed_along(other, yaw), 0.0)  # the leader's speed along the own heading
            want = self.gap + self.headway * v_lead
            if math.isfinite(self.brake):  # brake down to the leader's speed by the desired gap
                v_brake = math.sqrt(v_lead * v_lead + 2.0 * self.brake * max(ahead - want, 0.0))
                if v_brake < v_ref and not self._racing(track, reference_speed, states, j):
                    v_ref = v_brake
            if ahead >= want:
                continue
            frac = max(0.0, (ahead - self.min_gap) / max(want - self.min_gap, 1e-6))
            v_ref = min(v_ref, v_lead * frac)
        return v_ref
