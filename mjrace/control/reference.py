"""The reference a tracking controller follows, and the speed loop shared by the trackers.

A classical agent follows either

* the **racing line** (``context.raceline.path``, a :class:`~mjrace.tracks.Track` through the
  line, with the friction-limited speed profile ``context.raceline.speed(s)`` on the line's own
  arc length), or, when the race has no racing line,
* the **centerline** of the track, with a simple speed profile computed here from the centerline
  curvature (lateral-acceleration limit plus forward/backward acceleration passes), or
* a **lane** set by a planner: ``AgentObservation.target = (e_target, v_target)``, a lateral
  offset from the centerline (positive left) and a speed; the reference is then the offset curve
  of the centerline.

:class:`ReferencePath` hides which one is active behind one ``errors`` call that returns the
Frenet errors of the car to the reference, the reference curvature and the reference speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mjrace.errors import ConfigError
from mjrace.vehicle.tire import curriculum_tire, peak_slip


def wrap_angle(a: float) -> float:
    """Angle wrapped into ``[-pi, pi)``."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class FrenetTableConfig:
    """Resolution of the dense lookup table used for fast per-step Frenet projection.

    Attributes:
        step_m: spacing of the table samples along the path, metres (the chord error of a
            segment is ``step^2 / (8 R)``: 0.1 mm at 0.1 m on a 10 m radius).
        window_m: half-length of the search window around the previous arc length, metres; a
            car moves far less than this in one control step.
    """

    step_m: float = 0.1
    window_m: float = 4.0


@dataclass
class FrenetPoint:
    """A car's position in the Frenet frame of a path, with the path's local geometry.

    Attributes:
        s: arc length along the path, metres in ``[0, length)``.
        e: lateral offset, positive LEFT, metres.
        heading: path heading at ``s``, radians (unwrapped along the table).
        kappa: path curvature at ``s``, 1/m (positive in left turns).
        w_left: distance from the path to the left boundary at ``s``, metres.
        w_right: distance from the path to the right boundary at ``s``, metres.
    """

    s: float
    e: float
    heading: float
    kappa: float
    w_left: float
    w_right: float


class FrenetTable:
    """Fast scalar Frenet projection onto a :class:`~mjrace.tracks.Track` near a hint.

    :meth:`Track.to_frenet` is exact but costs ~250 us for one point (spline evaluations); a
    controller or the CBF needs it every step for one car whose arc length barely changes.
    This table samples the path densely once and projects onto the nearest chord inside a
    window around the hint (~10 us). Without a hint (first call, or when the car left the
    window) it falls back to the track's own projection.
    """

    def __init__(self, track, config: FrenetTableConfig | None = None):
        cfg = config or FrenetTableConfig()
        self.track = track
        self.config = cfg
        n = max(16, int(np.ceil(track.length / cfg.step_m)))
        s = np.linspace(0.0, track.length, n, endpoint=False)
        self.length = float(track.length)
        self.step = self.length / n
        self.n = n
        self.s = s
        self.xy = np.asarray(track.xy(s), dtype=float)
        self.heading = np.unwrap(np.asarray(track.heading(s), dtype=float))
        self.kappa = np.asarray(track.curvature(s), dtype=float)
        self.w_left = np.asarray(track.width_left(s), dtype=float)
        self.w_right = np.asarray(track.width_right(s), dtype=float)
        # Heading gain over one lap (2 pi for a simple loop) to wrap the unwrapped heading.
        self._turn = float(
            self.heading[-1]
            + wrap_angle(float(track.heading(0.0)) - self.heading[-1])
            - self.heading[0]
        )
        self._win = max(4, int(np.ceil(cfg.window_m / self.step)))
        self._offs = np.arange(-self._win, self._win + 1)
        # Python-float copies: scalar arithmetic on them is several times faster than on numpy
        # scalars, and the result feeds scalar controller code.
        self._xy_list = [(float(a), float(b)) for a, b in self.xy]
        self._heading_list = [float(v) for v in self.heading]
        self._kappa_list = [float(v) for v in self.kappa]
        self._wl_list = [float(v) for v in self.w_left]
        self._wr_list = [float(v) for v in self.w_right]

    def project(self, x: float, y: float, s_hint: float | None = None) -> FrenetPoint:
        """Frenet coordinates of ``(x, y)`` and the path geometry there."""
        x, y = float(x), float(y)
        if s_hint is None or not math.isfinite(s_hint):
            s0, _ = self.track.to_frenet(np.array([x, y]))
            s_hint = float(s0)
        n = self.n
        i0 = int(round((s_hint % self.length) / self.step)) % n
        for attempt in range(4):
            idx = (i0 + self._offs) % n
            d = self.xy[idx] - (x, y)
            k = int(np.argmin(d[:, 0] ** 2 + d[:, 1] ** 2))
            if 0 < k < len(idx) - 1:
                break
            if attempt < 2:
                i0 = int(idx[k])  # at the window edge: slide the window and look again
            else:  # the car jumped (reset, teleport): start from the global projection
                s0, _ = self.track.to_frenet(np.array([x, y]))
                i0 = int(round(float(s0) / self.step)) % n
        j = int(idx[k])
        # Project onto the chord after j, or the one before it when the point is behind j.
        xy = self._xy_list
        jn = (j + 1) % n
        ax, ay = xy[j]
        tx, ty = xy[jn][0] - ax, xy[jn][1] - ay
        seg2 = tx * tx + ty * ty
        t = ((x - ax) * tx + (y - ay) * ty) / seg2
        if t < 0.0:
            jn = j
            j = (j - 1) % n
            ax, ay = xy[j]
            tx, ty = xy[jn][0] - ax, xy[jn][1] - ay
            seg2 = tx * tx + ty * ty
            t = ((x - ax) * tx + (y - ay) * ty) / seg2
        t = min(max(t, 0.0), 1.0)
        e = (tx * (y - ay) - ty * (x - ax)) / math.sqrt(seg2)
        s = (j * self.step + t * self.step) % self.length
        hd, ka, wl, wr = self._heading_list, self._kappa_list, self._wl_list, self._wr_list
        h0 = hd[j]
        h1 = hd[jn] if jn != 0 else hd[0] + self._turn
        return FrenetPoint(
            s=s,
            e=e,
            heading=h0 + t * (h1 - h0),
            kappa=ka[j] + t * (ka[jn] - ka[j]),
            w_left=wl[j] + t * (wl[jn] - wl[j]),
            w_right=wr[j] + t * (wr[jn] - wr[j]),
        )


@dataclass(frozen=True)
class FallbackSpeedConfig:
    """Speed profile used when the race has no racing line (centerline reference).

    Attributes:
        lateral_accel_fraction: fraction of the tire-limited lateral acceleration
            ``(D_f + D_r) / m`` allowed in corners.
        accel_fraction: fraction of the same limit used as the longitudinal acceleration limit in
            the forward pass.
        brake_fraction: fraction used as the braking limit in the backward pass.
        step_m: spacing of the profile samples along the centerline, metres.
        v_max_fraction: fraction of the car's ``v_max`` used as the top speed.
    """

    lateral_accel_fraction: float = 0.7
    accel_fraction: float = 0.4
    brake_fraction: float = 0.5
    step_m: float = 1.0
    v_max_fraction: float = 0.9


#: Grip fractions for the speed of a planner's lane (the racing line uses the full g-g-v; a
#: lane keeps a margin, braking is through the rear drive force only: D_r / (D_f + D_r)).
LANE_SPEED = FallbackSpeedConfig(
    lateral_accel_fraction=0.9, accel_fraction=0.5, brake_fraction=0.45, step_m=0.5,
    v_max_fraction=1.0,
)


def accel_brake_passes(limit: np.ndarray, ds, a_acc: float, a_brk: float) -> np.ndarray:
    """A periodic speed profile under the pointwise ``limit``: forward (accel) and backward
    (brake) passes, each twice around the loop so that the seam is consistent. ``ds[i]`` (or a
    scalar) is the length from sample i to i + 1."""
    vl = np.asarray(limit, dtype=float).tolist()
    n = len(vl)
    dl = np.broadcast_to(np.asarray(ds, dtype=float), (n,)).tolist()
    for _ in range(2):
        for i in range(n):
            j = (i + 1) % n
            vl[j] = min(vl[j], math.sqrt(vl[i] ** 2 + 2.0 * a_acc * dl[i]))
    for _ in range(2):
        for i in range(n - 1, -1, -1):
            j = (i - 1) % n
            vl[j] = min(vl[j], math.sqrt(vl[i] ** 2 + 2.0 * a_brk * dl[j]))
    return np.asarray(vl)


def _three_pass(kappa: np.ndarray, ds: np.ndarray, v_top: float, a_lat: float, a_acc: float,
                a_brk: float) -> np.ndarray:
    """Periodic speed profile: the lateral limit, then :func:`accel_brake_passes`."""
    v = np.minimum(v_top, np.sqrt(a_lat / np.maximum(np.abs(kappa), 1e-9)))
    return accel_brake_passes(v, ds, a_acc, a_brk)


def _limits(car, config: FallbackSpeedConfig) -> tuple[float, float, float]:
    a_grip = (float(car.D_f) + float(car.D_r)) / float(car.m)
    a = (config.lateral_accel_fraction * a_grip, config.accel_fraction * a_grip,
         config.brake_fraction * a_grip)
    if min(a) <= 0:
        raise ConfigError("fallback speed profile: acceleration fractions must be positive")
    return a


def centerline_speed_profile(
    track, car, config: FallbackSpeedConfig
) -> tuple[np.ndarray, np.ndarray]:
    """A periodic speed profile ``(s, v)`` on the centerline from curvature and grip limits.

    The profile is the usual three-pass construction: the lateral limit ``sqrt(a_lat / |kappa|)``
    capped by the top speed, then a forward pass (acceleration limit) and a backward pass (braking
    limit), each run twice around the loop so that the start/finish seam is consistent.
    """
    a_lat, a_acc, a_brk = _limits(car, config)
    s = track.sample(config.step_m)
    ds = np.full(len(s), track.length / len(s))
    v = _three_pass(track.curvature(s), ds, config.v_max_fraction * float(car.v_max),
                    a_lat, a_acc, a_brk)
    return s, v


def offset_speed_profiles(
    track, car, offsets: np.ndarray, config: FallbackSpeedConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Speed profiles of the curves at constant lateral offsets ``offsets`` from the centerline.

    The curve at offset ``e`` has curvature ``kappa / (1 - kappa e)`` and length element
    ``(1 - kappa e) ds``. Returns ``(s, v)`` with ``v`` of shape ``(len(offsets), len(s))`` on the
    centerline's arc length ``s``: the speed a car may have on that lane at ``s``.
    """
    a_lat, a_acc, a_brk = _limits(car, config)
    s = track.sample(config.step_m)
    ds = track.length / len(s)
    kc = track.curvature(s)
    v_top = config.v_max_fraction * float(car.v_max)
    out = np.zeros((len(offsets), len(s)))
    for k, e in enumerate(np.asarray(offsets, dtype=float)):
        stretch = np.maximum(1.0 - kc * e, 1e-3)
        out[k] = _three_pass(kc / stretch, ds * stretch, v_top, a_lat, a_acc, a_brk)
    return s, out


@dataclass
class ReferenceErrors:
    """The car's errors to the active reference at one instant.

    Attributes:
        s: arc length of the closest reference point on the followed path (racing line or
            centerline), metres.
        e1: lateral error to the reference, positive when the car is LEFT of it, metres.
        e2: heading error ``yaw - reference heading``, radians in ``[-pi, pi)``.
        e1_dot: time derivative of ``e1`` (``vx sin e2 + vy cos e2``), m/s.
        e2_dot: time derivative of ``e2`` (``omega - kappa * s_dot``), rad/s.
        kappa: curvature of the reference at the car, 1/m (positive in left turns).
        v_ref: reference speed (already looked ahead by the caller's preview), m/s.
    """

    s: float
    e1: float
    e2: float
    e1_dot: float
    e2_dot: float
    kappa: float
    v_ref: float


class ReferencePath:
    """Racing line (or centerline) reference with speed profile and optional planner lane.

    Args:
        track: the track raced on (its centerline is the lane reference).
        car: the car's parameters (for the fallback speed profile).
        raceline: the racing line result, or ``None`` to follow the centerline.
        fallback: speed profile settings used without a racing line.
    """

    def __init__(self, track, car, raceline=None, fallback: FallbackSpeedConfig | None = None,
                 lane_speed: FallbackSpeedConfig | None = None, lane_offsets: int = 9):
        self.track = track
        self.car = car
        self.raceline = raceline
        self._lane_speed_cfg = lane_speed or LANE_SPEED
        self._n_lane_offsets = lane_offsets
        self._lane_profiles: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._profile: tuple[np.ndarray, np.ndarray] | None
        if raceline is not None:
            self.path = raceline.path
            self._profile = None
            s_p, v_p, s0 = np.asarray(raceline.s, dtype=float), np.asarray(raceline.vx, dtype=float), 0.0
        else:
            self.path = track
            self._profile = centerline_speed_profile(track, car, fallback or FallbackSpeedConfig())
            s_p, v_p = (np.asarray(a, dtype=float) for a in self._profile)
            s0 = float(s_p[0])  # a centerline profile may start after s = 0
        self._s_hint_path: float | None = None
        self._s_hint_center: float | None = None
        # the speed profile as one periodic table over the followed path, from s0 to s0 + length
        # (built once: the control loop looks it up several times per step)
        self._speed_s0 = s0
        self._speed_s = np.append(s_p, s0 + float(self.path.length))
        self._speed_v = np.append(v_p, float(v_p[0]))

    def reset(self) -> None:
        """Forget the projection hints (call at the start of an episode)."""
        self._s_hint_path = None
        self._s_hint_center = None

    def _speed_table(self, s_path):
        """Periodic linear interpolation of the profile table at ``s_path`` (scalar or array)."""
        s0 = self._speed_s0
        return np.interp(np.mod(np.subtract(s_path, s0), self.path.length) + s0, self._speed_s, self._speed_v)

    def speed(self, s_path: float) -> float:
        """Profile speed at arc length ``s_path`` of the followed path (periodic)."""
        return float(self._speed_table(float(s_path)))

    def min_speed_ahead(self, s_path: float, distance: float, samples: int) -> float:
        """Smallest profile speed over ``[s_path, s_path + distance]`` (``samples`` points)."""
        if distance <= 0 or samples <= 1:
            return self.speed(s_path)
        pts = float(s_path) + distance * np.arange(samples) / (samples - 1)
        return float(np.min(self._speed_table(pts)))

    def lane_speed_ahead(self, s_center: float, lane: float, distance: float, samples: int) -> float:
        """Smallest speed allowed on the lane at offset ``lane`` over the next ``distance`` m.

        Speed profiles of constant-offset curves (:func:`offset_speed_profiles`) are built once,
        on first use, for offsets across the track; the lane's speed is interpolated between
        the two nearest. A planner's lane then gets a braking point for its own curvature,
        which the racing line's profile does not give.
        """
        if self._lane_profiles is None:
            w = float(max(np.max(self.track.width_left(self.track.sample(1.0))),
                          np.max(self.track.width_right(self.track.sample(1.0)))))
            offs = np.linspace(-w, w, self._n_lane_offsets)
            s_grid, v = offset_speed_profiles(self.track, self.car, offs, self._lane_speed_cfg)
            self._lane_profiles = (offs, s_grid, v)
        offs, s_grid, v = self._lane_profiles
        L = self.track.length
        k = int(np.clip(np.searchsorted(offs, lane) - 1, 0, len(offs) - 2))
        w1 = float(np.clip((lane - offs[k]) / (offs[k + 1] - offs[k]), 0.0, 1.0))
        n = max(samples, 2) if distance > 0 else 1
        pts = (s_center + np.linspace(0.0, max(distance, 0.0), n)) % L
        v0 = np.interp(pts, s_grid, v[k], period=L)
        v1 = np.interp(pts, s_grid, v[k + 1], period=L)
        return float(np.min((1.0 - w1) * v0 + w1 * v1))

    def _path_errors(self, path, xy, yaw, vx, vy, om, v_target, preview_s, preview_samples):
        s, e = self.project_center(xy)
        e_ref, psi_ref, kappa = path.at(s)
        psi_c = float(self.track.heading_curvature_at(s)[0])
        e2 = wrap_angle(yaw - psi_ref)
        c, sn = math.cos(e2), math.sin(e2)
        e1 = (e - e_ref) * math.cos(psi_ref - psi_c)
        e1_dot = vx * sn + vy * c
        s_dot = (vx * c - vy * sn) / max(1.0 - kappa * (e - e_ref), 1e-3)
        e2_dot = om - kappa * s_dot
        v_ref = path.speed_ahead(s, preview_s, preview_samples)
        if v_target is not None:
            v_ref = min(v_ref, float(v_target))
        return ReferenceErrors(s, e1, e2, e1_dot, e2_dot, kappa, v_ref)

    @staticmethod
    def _project(curve, xy: np.ndarray, hint: float | None) -> tuple[float, float]:
        """``(s, e)`` of ``xy`` on ``curve``: a global search without a hint, else scalar Newton
        steps from it (:meth:`~mjrace.tracks.Track.project_near`, which falls back to the search)."""
        if hint is None:
            s, e = curve.to_frenet(xy)
            return float(s), float(e)
        return curve.project_near(float(xy[0]), float(xy[1]), hint)

    def project_path(self, xy: np.ndarray) -> tuple[float, float]:
        """``(s, e)`` of ``xy`` on the followed path, keeping a hint for the next call."""
        s, e = self._project(self.path, xy, self._s_hint_path)
        self._s_hint_path = s
        return s, e

    def project_center(self, xy: np.ndarray) -> tuple[float, float]:
        """``(s, e)`` of ``xy`` on the centerline, keeping a hint for the next call."""
        s, e = self._project(self.track, xy, self._s_hint_center)
        self._s_hint_center = s
        return s, e

    def errors(
        self,
        state: np.ndarray,
        lane_offset: float | None = None,
        v_target: float | None = None,
        preview_s: float = 0.0,
        preview_samples: int = 1,
        path=None,
    ) -> ReferenceErrors:
        """Frenet errors of ``state`` to the racing line, or to the lane ``lane_offset``.

        Args:
            state: ``(x, y, yaw, vx, vy, omega)``.
            lane_offset: planner lane offset from the centerline (positive left); ``None`` follows
                the racing line (or the centerline without one).
            v_target: planner speed, capped by the racing-line profile ahead; ``None`` uses the
                speed profile.
            preview_s: distance ahead over which the profile minimum is taken (braking preview).
            preview_samples: number of samples in that window.
            path: an :class:`~mjrace.control.offset_path.OffsetPath` to follow instead (its own
                speed profile, capped by ``v_target``).
        """
        x, y, yaw, vx, vy, om = (float(v) for v in state[:6])
        xy = np.array([x, y])
        if path is not None:
            return self._path_errors(path, xy, yaw, vx, vy, om, v_target, preview_s, preview_samples)
        if lane_offset is None:
            s, e = self.project_path(xy)
            ref = self.path
            e1 = e
        else:
            s, e = self.project_center(xy)
            ref = self.track
            e1 = e - float(lane_offset)
        psi_ref, kappa_c = ref.heading_curvature_at(s)
        if lane_offset is not None:
            # Curvature of the offset curve at lateral offset e_t: kappa / (1 - kappa e_t).
            kappa = kappa_c / max(1.0 - kappa_c * float(lane_offset), 1e-3)
        else:
            kappa = kappa_c
        e2 = wrap_angle(yaw - psi_ref)
        c, sn = math.cos(e2), math.sin(e2)
        e1_dot = vx * sn + vy * c
        s_dot = (vx * c - vy * sn) / max(1.0 - kappa_c * e, 1e-3)
        e2_dot = om - kappa_c * s_dot
        if v_target is not None:
            # A planner's speed is a request: never above what the racing-line profile allows
            # over the braking preview (the planner only sees checkpoints, not the corner between).
            v_ref = float(v_target)
            if lane_offset is not None:
                v_ref = min(v_ref, self.lane_speed_ahead(s, float(lane_offset), preview_s,
                                                         preview_samples))
            elif self.raceline is not None:
                v_ref = min(v_ref, self.min_speed_ahead(s, preview_s, preview_samples))
        elif lane_offset is None:
            v_ref = self.min_speed_ahead(s, preview_s, preview_samples)
        else:
            # A lane without a speed: use the racing-line profile at the matching place.
            if self.raceline is not None:
                s_line, _ = self.project_path(xy)
                v_ref = self.min_speed_ahead(s_line, preview_s, preview_samples)
            else:
                v_ref = self.min_speed_ahead(s, preview_s, preview_samples)
        return ReferenceErrors(s, e1, e2, e1_dot, e2_dot, kappa, v_ref)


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
