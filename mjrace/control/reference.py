"""The reference a tracking controller follows: racing line, centerline or a planner's lane.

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
The trackers' speed loop and steering clamp are in :mod:`mjrace.control.speed_control`, the dense
Frenet lookup table in :mod:`mjrace.control.frenet`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mjrace.control.frenet import fresh_hint, project_hinted, wrap_angle
from mjrace.errors import ConfigError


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


def raceline_speeds(track, raceline, s: np.ndarray, e: np.ndarray) -> np.ndarray:
    """The racing line's profile speed at the centerline places ``(s, e)`` (points on it)."""
    s_rl, _ = raceline.path.to_frenet(track.to_cartesian(s, e), yaw=track.heading(s))
    return np.asarray(raceline.speed(s_rl), dtype=float)


def accel_brake_passes(limit: np.ndarray, ds, a_acc: float, a_brk: float,
                       start: tuple[int, float] | None = None) -> np.ndarray:
    """A periodic speed profile under the pointwise ``limit``: forward (accel) and backward
    (brake) passes, each twice around the loop so that the seam is consistent. ``ds[i]`` (or a
    scalar) is the length from sample i to i + 1.

    ``start = (i, v)``: a car is at sample ``i`` at speed ``v``; the forward pass starts there
    from ``min(limit[i], v)`` and goes once around to the sample behind it, instead of wrapping
    (what lies behind a car cannot cap what it reaches ahead); the backward pass stays periodic."""
    vl = np.asarray(limit, dtype=float).tolist()
    n = len(vl)
    dl = np.broadcast_to(np.asarray(ds, dtype=float), (n,)).tolist()
    if start is None:  # twice around from sample 0
        first, steps = 0, 2 * n
    else:  # once around from the car, to the sample behind it
        first, steps = int(start[0]) % n, n - 1
        vl[first] = min(vl[first], max(float(start[1]), 0.0))
    for k in range(steps):
        i = (first + k) % n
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
        self._center_speed: tuple[np.ndarray, np.ndarray] | None = None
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
        # Projection hints: the last (s, control step) on the followed path and on the centerline.
        # A hint older than the previous control step is stale (the tracker switched between the
        # racing line, a lane and a plan path meanwhile, and the car moved on): Newton steps from
        # it walk at most hint_window_m per call, and a plan path taken up again 47 m after its
        # hint gave four steps of garbage errors and full lock at 20 m/s. Stale hints search.
        self._hint_path: tuple[float, int] | None = None
        self._hint_center: tuple[float, int] | None = None
        self._step = 0
        # the speed profile as one periodic table over the followed path, from s0 to s0 + length
        # (built once: the control loop looks it up several times per step)
        self._speed_s0 = s0
        self._speed_s = np.append(s_p, s0 + float(self.path.length))
        self._speed_v = np.append(v_p, float(v_p[0]))

    def reset(self) -> None:
        """Forget the projection hints (call at the start of an episode)."""
        self._hint_path = None
        self._hint_center = None
        self._step = 0

    def _speed_table(self, s_path):
        """Periodic linear interpolation of the profile table at ``s_path`` (scalar or array)."""
        s0 = self._speed_s0
        return np.interp(np.mod(np.subtract(s_path, s0), self.path.length) + s0, self._speed_s, self._speed_v)

    def speed(self, s_path: float) -> float:
        """Profile speed at arc length ``s_path`` of the followed path (periodic)."""
        return float(self._speed_table(float(s_path)))

    def center_speed(self, s_center: float) -> float:
        """The profile's speed where the followed path crosses the centerline normal at
        centerline arc length ``s_center`` (a table on a 1 m grid, built on first use)."""
        if self._center_speed is None:
            track = self.track
            grid = track.sample(1.0)
            if self.raceline is None:
                v = self._speed_table(grid)
            else:
                e = np.asarray(self.raceline.offset_at(grid), dtype=float)
                v = raceline_speeds(track, self.raceline, grid, e)
            self._center_speed = (np.asarray(grid, dtype=float), np.asarray(v, dtype=float))
        grid, v = self._center_speed
        return float(np.interp(float(s_center) % self.track.length, grid, v, period=self.track.length))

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
        s, e = self.project_center(xy, yaw)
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

    def _project(self, curve, xy: np.ndarray, hint: tuple[float, int] | None,
                 yaw: float | None) -> tuple[float, float]:
        """``(s, e)`` of ``xy`` on ``curve``: a global search without a fresh hint (set in this
        control step or the previous one; on the branch running along ``yaw`` where the curve
        crosses or nears itself), else scalar Newton steps from it
        (:meth:`~mjrace.tracks.Track.project_near`, which falls back to the search)."""
        return project_hinted(curve, float(xy[0]), float(xy[1]), yaw, fresh_hint(hint, self._step))

    def project_path(self, xy: np.ndarray, yaw: float | None = None) -> tuple[float, float]:
        """``(s, e)`` of ``xy`` on the followed path, keeping a hint for the next call."""
        s, e = self._project(self.path, xy, self._hint_path, yaw)
        self._hint_path = (s, self._step)
        return s, e

    def project_center(self, xy: np.ndarray, yaw: float | None = None) -> tuple[float, float]:
        """``(s, e)`` of ``xy`` on the centerline, keeping a hint for the next call (``yaw``:
        the car's heading, for a search without one)."""
        s, e = self._project(self.track, xy, self._hint_center, yaw)
        self._hint_center = (s, self._step)
        return s, e

    def errors(
        self,
        state: np.ndarray,
        lane_offset: float | None = None,
        v_target: float | None = None,
        preview_s: float = 0.0,
        preview_samples: int = 1,
        path=None,
        lane_rate: float = 0.0,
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
            lane_rate: the lane's sideways speed (m/s, positive left): its heading is the
                centerline's turned by ``atan(lane_rate / vx)``, so that the heading error is to
                the moving lane.
        """
        x, y, yaw, vx, vy, om = (float(v) for v in state[:6])
        xy = np.array([x, y])
        self._step += 1  # one errors() call per control step: hints of older steps are stale
        if path is not None:
            return self._path_errors(path, xy, yaw, vx, vy, om, v_target, preview_s, preview_samples)
        if lane_offset is None:
            s, e = self.project_path(xy, yaw)
            ref = self.path
            e1 = e
        else:
            s, e = self.project_center(xy, yaw)
            ref = self.track
            e1 = e - float(lane_offset)
        psi_ref, kappa_c = ref.heading_curvature_at(s)
        lane_angle = math.atan2(lane_rate, max(vx, 1.0)) if lane_rate else 0.0
        psi_ref += lane_angle
        if lane_offset is not None:
            # Curvature of the offset curve at lateral offset e_t: kappa / (1 - kappa e_t).
            kappa = kappa_c / max(1.0 - kappa_c * float(lane_offset), 1e-3)
        else:
            kappa = kappa_c
        e2 = wrap_angle(yaw - psi_ref)
        c, sn = math.cos(e2), math.sin(e2)
        e1_dot = vx * sn + vy * c
        if lane_angle:  # the speed along the centerline, from the heading to it
            c, sn = math.cos(e2 + lane_angle), math.sin(e2 + lane_angle)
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
                s_line, _ = self.project_path(xy, yaw)
                v_ref = self.min_speed_ahead(s_line, preview_s, preview_samples)
            else:
                v_ref = self.min_speed_ahead(s, preview_s, preview_samples)
        return ReferenceErrors(s, e1, e2, e1_dot, e2_dot, kappa, v_ref)


