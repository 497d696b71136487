"""A reference path given as a lateral offset from the centerline, ``e_ref(s)``, with its speed.

The racing line is one such path (``Raceline.offset_at``); a high-level plan is another: the
racing line, moved at the planned checkpoints to the planned lanes. :class:`OffsetPath` holds
``e_ref`` on a periodic grid of centerline arc length, its slope and curvature, and a speed
profile for the path (lateral grip limit on the path's own curvature, then forward and backward
passes), so that a tracker (:mod:`mjrace.control.lqr`) can follow it with feed-forward and brake
in time for the path's corners, which the racing line's own profile does not know about.

The geometry of the offset curve ``p(s) = c(s) + e(s) n(s)`` (heading, curvature, length) is
taken from its own points on the grid rather than from Frenet formulas in ``1 - kappa_c e``:
the racing line cuts hairpins where the centerline's normals converge and those formulas are
ill-conditioned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from mjrace.control.reference import accel_brake_passes, raceline_speeds
from mjrace.errors import ConfigError


@dataclass(frozen=True)
class OffsetPathConfig:
    """Speed profile and smoothing of plan paths.

    Attributes:
        step_m: grid spacing along the centerline, metres.
        lateral_accel_fraction: fraction of ``(D_f + D_r) / m`` allowed in the path's corners.
        accel_fraction: fraction of the same used as the acceleration limit (forward pass).
        brake_fraction: fraction used as the braking limit (backward pass; the paper's car brakes
            through the rear drive force only, ``D_r / (D_f + D_r)`` of the grip).
        edge_margin_m: the path keeps at least this far from each boundary, beyond the car's half
            width.
        smoothing_m: standard deviation of the periodic Gaussian smoothing of ``e_ref`` before
            its derivatives are taken (piecewise-linear offset tables have curvature spikes).
        lead_in_m: a path that starts off the racing line where the car is keeps that offset
            for this distance behind the car (:func:`smoothstep_deviation`), a few smoothing
            widths, so that the smoothing does not blend the reference at the car with the line.
    """

    step_m: float = 0.5
    lateral_accel_fraction: float = 0.95
    accel_fraction: float = 0.5
    brake_fraction: float = 0.45
    edge_margin_m: float = 0.2
    smoothing_m: float = 1.0
    lead_in_m: float = 5.0


class OffsetPath:
    """``e_ref(s)`` on the centerline of ``track``, with slope, curvature and speed profile.

    Args:
        track: the track.
        car: the car's parameters (grip for the speed profile, width for the margins).
        offsets: ``e_ref`` at the grid points ``track.sample(config.step_m)``.
        config: grid, grip fractions and margins.
        v_top: top speed of the profile (default: the car's ``v_max``).
        v_limit: optional speed limit per grid point that replaces the curvature limit where it
            is given (finite): the racing line's own speeds where the path is the racing line.
            The forward and backward passes then make the whole profile feasible.
        start: ``(s, v)``, a car at centerline arc length ``s`` driving at ``v`` (m/s): the
            profile's forward pass starts there, from that speed (:func:`accel_brake_passes`),
            so that nothing behind the car (a lead-in's step back to the line) caps the speed
            at the car. ``None``: periodic passes.
    """

    def __init__(self, track, car, offsets: np.ndarray, config: OffsetPathConfig | None = None,
                 v_top: float | None = None, v_limit: np.ndarray | None = None,
                 start: tuple[float, float] | None = None) -> None:
        self.track = track
        self.car = car
        self.config = cfg = config or OffsetPathConfig()
        self.s = track.sample(cfg.step_m)
        n = len(self.s)
        if np.shape(offsets) != (n,):
            raise ConfigError(f"OffsetPath: offsets must have shape ({n},), got {np.shape(offsets)}")
        half = 0.5 * float(car.width) + cfg.edge_margin_m
        lo = -(track.width_right(self.s) - half)
        hi = track.width_left(self.s) - half
        self.ds = track.length / n
        e = np.clip(np.asarray(offsets, dtype=float), lo, hi)
        if cfg.smoothing_m > 0:
            e = gaussian_filter1d(e, cfg.smoothing_m / self.ds, mode="wrap")
        self.e = e
        kc = track.curvature(self.s)
        self.kc = kc
        # Geometry from the curve's own points (exact to the grid): near tight corners the
        # centerline normals converge (1 - kappa_c e -> 0) and offset formulas break down.
        xy = track.to_cartesian(self.s, self.e)
        d1 = (np.roll(xy, -1, axis=0) - np.roll(xy, 1, axis=0)) * 0.5
        d2 = np.roll(xy, -1, axis=0) - 2.0 * xy + np.roll(xy, 1, axis=0)
        speed = np.hypot(d1[:, 0], d1[:, 1])
        self.kappa = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.maximum(speed, 1e-9) ** 3
        self._cos = d1[:, 0] / np.maximum(speed, 1e-9)
        self._sin = d1[:, 1] / np.maximum(speed, 1e-9)
        seg = np.hypot(*(np.roll(xy, -1, axis=0) - xy).T)
        stretch = seg / self.ds
        a_grip = (float(car.D_f) + float(car.D_r)) / float(car.m)
        top = float(car.v_max) if v_top is None else float(v_top)
        a_lat = cfg.lateral_accel_fraction * a_grip
        lim = np.minimum(top, np.sqrt(a_lat / np.maximum(np.abs(self.kappa), 1e-9)))
        if v_limit is not None:
            v_limit = np.asarray(v_limit, dtype=float)
            lim = np.where(np.isfinite(v_limit), v_limit, lim)
        seed = None if start is None else (int((float(start[0]) % track.length) / self.ds) % n,
                                           float(start[1]))
        self.v = accel_brake_passes(lim, self.ds * stretch, cfg.accel_fraction * a_grip,
                                    cfg.brake_fraction * a_grip, start=seed)
        self._inv = 1.0 / self.ds

    @classmethod
    def from_raceline(cls, track, car, raceline, config: OffsetPathConfig | None = None) -> OffsetPath:
        """The racing line as an offset path, with the racing line's own speed profile."""
        cfg = config or OffsetPathConfig()
        s = track.sample(cfg.step_m)
        e = np.asarray(raceline.offset_at(s), dtype=float)
        return cls(track, car, e, cfg, v_limit=raceline_speeds(track, raceline, s, e))

    def _interp(self, arr: np.ndarray, s: float) -> float:
        x = (s % self.track.length) * self._inv
        i = int(x)
        f = x - i
        n = len(arr)
        return float(arr[i % n] * (1.0 - f) + arr[(i + 1) % n] * f)

    def offsets(self, s: np.ndarray) -> np.ndarray:
        """The path's centerline offsets at the centerline arc lengths ``s`` (an array; the
        same interpolation as :meth:`at`)."""
        x = np.mod(np.asarray(s, dtype=float), self.track.length) * self._inv
        i = np.floor(x).astype(int)
        f = x - i
        n = len(self.e)
        return self.e[i % n] * (1.0 - f) + self.e[(i + 1) % n] * f

    def at(self, s: float) -> tuple[float, float, float]:
        """``(e_ref, psi_ref, kappa_path)`` at centerline arc length ``s``: the path's offset,
        heading (radians, world frame) and curvature."""
        c, sn = self._interp(self._cos, s), self._interp(self._sin, s)
        return self._interp(self.e, s), math.atan2(sn, c), self._interp(self.kappa, s)

    def speed_ahead(self, s: float, distance: float, samples: int) -> float:
        """Smallest profile speed over ``[s, s + distance]``."""
        if distance <= 0 or samples <= 1:
            return self._interp(self.v, s)
        return min(self._interp(self.v, s + distance * k / (samples - 1)) for k in range(samples))


def merge_length(d0: float, slope: float, min_radius: float, speed: float = 0.0,
                 lateral_accel: float = math.inf) -> float:
    """Length (m) of a smoothstep merge that moves a path ``d0`` metres sideways with a lateral
    slope of at most ``slope`` (metres sideways per metre; a smoothstep of ``d`` over ``l`` is
    steepest at ``1.5 d / l``), a bend of at most ``1 / min_radius`` (it bends by up to
    ``6 d / l^2``) and, for a car at ``speed`` (m/s), at most ``lateral_accel`` (m/s^2) of
    sideways acceleration from the bend (``6 d v^2 / l^2``)."""
    d = abs(float(d0))
    if not (slope > 0 and min_radius > 0 and lateral_accel > 0):
        raise ConfigError(
            f"merge_length: slope, min_radius and lateral_accel must be > 0, got {slope}, {min_radius}, {lateral_accel}"
        )
    length = max(1.5 * d / slope, math.sqrt(6.0 * d * min_radius))
    if math.isfinite(lateral_accel):
        length = max(length, math.sqrt(6.0 * d * float(speed) ** 2 / lateral_accel))
    return length


def heading_deviation(s_grid: np.ndarray, length: float, s0: float, d0: float, angle: float,
                      max_slope: float = 0.5) -> np.ndarray:
    """Deviation from the racing line along the straight line through a car ``d0`` metres off
    the line at centerline arc length ``s0``, pointing ``angle`` radians off the line's
    direction: ``d0 + tan(angle) (s - s0)`` (slope clipped to ``max_slope``; ``s - s0`` taken
    within half a lap). A car on the line and along it gets 0; one on the grid, pointing along
    the centerline, the lane it stands in (to first order)."""
    rel = (np.asarray(s_grid, dtype=float) - s0 + 0.5 * length) % length - 0.5 * length
    a = (float(angle) + math.pi) % (2.0 * math.pi) - math.pi
    slope = float(np.clip(math.tan(float(np.clip(a, -1.2, 1.2))), -max_slope, max_slope))
    return float(d0) + slope * rel


def line_heading(track, raceline, s: float) -> float:
    """The racing line's direction (rad, world frame) where it crosses the centerline normal at
    arc length ``s``."""
    xy = track.to_cartesian(float(s), float(raceline.offset_at(float(s))))
    s_rl, _ = raceline.path.to_frenet(xy, yaw=track.heading(float(s)))
    return float(raceline.path.heading(float(s_rl)))


def merge_path(track, car, raceline, s0: float, d0: float, length: float,
               config: OffsetPathConfig | None = None, yaw: float | None = None,
               speed: float | None = None) -> OffsetPath:
    """A path from where a car is (``d0`` metres off the racing line at centerline arc length
    ``s0``: the start grid, a held lane) onto the line, blended (smoothstep) over ``length``
    metres, with its own speed profile on the blend and the line's beyond. It leaves the car
    along its heading ``yaw`` (:func:`heading_deviation`; ``None``: along the centerline, the
    way a car on the grid points). ``speed``: the car's speed, where the profile's forward pass
    starts (``OffsetPath``'s ``start``); ``None``: periodic passes."""
    cfg = config or OffsetPathConfig()
    grid = track.sample(cfg.step_m)
    L = float(track.length)
    base = np.asarray(raceline.offset_at(grid), dtype=float)
    heading = float(track.heading(s0)) if yaw is None else float(yaw)
    first = heading_deviation(grid, L, float(s0), float(d0), heading - line_heading(track, raceline, s0))
    dev = smoothstep_deviation(grid, L, [float(s0), float(s0) + float(length)], [0.0, 0.0],
                               lead_in=cfg.lead_in_m, first=first)
    v_limit = np.where(np.abs(dev) < 1e-6, raceline_speeds(track, raceline, grid, base), np.nan)
    return OffsetPath(track, car, base + dev, cfg, v_limit=v_limit,
                      start=None if speed is None else (float(s0), float(speed)))


def smoothstep_deviation(s_grid: np.ndarray, length: float, knots_s: list[float],
                         knots_d: list[float], lead_in: float = 0.0,
                         first: np.ndarray | None = None) -> np.ndarray:
    """A C1 deviation profile through ``(knots_s, knots_d)`` (unwrapped, increasing arc lengths),
    smoothstep between knots, zero outside them; evaluated on the periodic ``s_grid``.

    ``lead_in`` metres behind the first knot keep its value: a path that starts where a car is
    (off the line) must not step back to the line just behind the car, where
    :class:`OffsetPath`'s smoothing would pull the reference at the car half-way to the line.
    ``first``, a deviation profile on ``s_grid`` (the path the car follows now), replaces the
    first knot's constant value over the lead-in and the first interval, which then blends from
    that path into the second knot: the new path leaves the car along its current path (same
    offset, same heading) instead of along the racing line's direction at its offset.
    """
    d = np.zeros(len(s_grid))
    if len(knots_s) < 2:
        return d
    s0 = knots_s[0]
    rel = (s_grid - s0) % length  # distance ahead of the first knot
    ks = np.asarray(knots_s, dtype=float) - s0
    kd = np.asarray(knots_d, dtype=float)
    base0 = np.full(len(s_grid), kd[0]) if first is None else np.asarray(first, dtype=float)
    if lead_in > 0:
        behind = rel >= length - lead_in
        d[behind] = base0[behind]
    for a in range(len(ks) - 1):
        lo, hi = ks[a], ks[a + 1]
        m = (rel >= lo) & (rel < hi)
        t = (rel[m] - lo) / max(hi - lo, 1e-9)
        w = t * t * (3.0 - 2.0 * t)
        start = base0[m] if a == 0 else kd[a]
        d[m] = start * (1.0 - w) + kd[a + 1] * w
    return d
