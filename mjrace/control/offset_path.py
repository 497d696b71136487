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

from mjrace.control.reference import accel_brake_passes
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
    """

    step_m: float = 0.5
    lateral_accel_fraction: float = 0.95
    accel_fraction: float = 0.5
    brake_fraction: float = 0.45
    edge_margin_m: float = 0.2
    smoothing_m: float = 1.0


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
    """

    def __init__(self, track, car, offsets: np.ndarray, config: OffsetPathConfig | None = None,
                 v_top: float | None = None, v_limit: np.ndarray | None = None) -> None:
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
        self.v = accel_brake_passes(lim, self.ds * stretch, cfg.accel_fraction * a_grip,
                          cfg.brake_fraction * a_grip)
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


def raceline_speeds(track, raceline, s: np.ndarray, e: np.ndarray) -> np.ndarray:
    """The racing line's profile speed at the centerline places ``(s, e)`` (points on it)."""
    s_rl, _ = raceline.path.to_frenet(track.to_cartesian(s, e))
    return np.asarray(raceline.speed(s_rl), dtype=float)


def smoothstep_deviation(s_grid: np.ndarray, length: float, knots_s: list[float],
                         knots_d: list[float]) -> np.ndarray:
    """A C1 deviation profile through ``(knots_s, knots_d)`` (unwrapped, increasing arc lengths),
    smoothstep between knots, zero outside them; evaluated on the periodic ``s_grid``."""
    d = np.zeros(len(s_grid))
    if len(knots_s) < 2:
        return d
    s0 = knots_s[0]
    rel = (s_grid - s0) % length  # distance ahead of the first knot
    ks = np.asarray(knots_s, dtype=float) - s0
    kd = np.asarray(knots_d, dtype=float)
    for a in range(len(ks) - 1):
        lo, hi = ks[a], ks[a + 1]
        m = (rel >= lo) & (rel < hi)
        t = (rel[m] - lo) / max(hi - lo, 1e-9)
        w = t * t * (3.0 - 2.0 * t)
        d[m] = kd[a] * (1.0 - w) + kd[a + 1] * w
    return d
