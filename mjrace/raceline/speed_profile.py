"""Friction-limited speed profile along a path: the classic forward-backward pass.

Given arc lengths ``s_i`` and curvatures ``kappa_i`` of a closed (or open) path and a g-g-v
diagram, the speed profile is the fastest ``v(s)`` such that at every point

* the lateral acceleration ``v^2 |kappa|`` is within ``a_lat_max(v)``, and
* the longitudinal acceleration ``a_x = d(v^2/2)/ds`` is within the ellipse
  ``|a_x| <= a_x,max(v) sqrt(1 - (v^2 kappa / a_lat_max(v))^2)`` (``a_long_accel`` when speeding
  up, ``a_long_brake`` when slowing down), and ``v <= v_max``.

It is computed as ``v = min(v_lim, v_fwd, v_bwd)``: ``v_lim`` from the lateral limit alone, the
forward pass integrating the largest acceleration from the slowest point, the backward pass
integrating the largest deceleration backwards. On a closed loop both passes start at the point
of lowest ``v_lim`` (whose speed can be no higher than that, so the passes give an upper bound
that is reached) and run once round the loop.

The lap time assumes a constant acceleration on each segment:
``dt_i = 2 ds_i / (v_i + v_{i+1})``.

On a road with elevation and banking (a :class:`Terrain` along the path) gravity enters the
limits (a point mass on the road surface, grade ``theta``, banking ``phi`` positive with the left
edge higher, vertical curvature ``kappa_v`` of the path's height profile, > 0 in a dip):

* the tires carry the in-plane lateral force ``v^2 kappa cos(phi) + g cos(theta) sin(phi)``
  (a corner banked into the turn needs less), within ``a_lat_max(v)``;
* the longitudinal force ``a_x + g sin(theta)`` (climbing costs traction, a downhill brakes
  worse), within the ellipse as above;
* the road presses on the car with ``g cos(theta) cos(phi) - v^2 kappa sin(phi) + v^2 kappa_v``
  per unit mass, which must stay above ``Terrain.min_load_fraction`` of ``g``: over a crest
  faster than that the car leaves the road.

The tire forces of eq. 2 do not depend on the load (``D`` is a force), so the friction limits
are not scaled by it. Without a terrain (a flat road) the profile is the plain one, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mjrace.errors import RacelineError
from mjrace.raceline.ggv import GGV

#: gravitational acceleration of the terrain terms (m/s^2)
GRAVITY = 9.81


@dataclass(frozen=True)
class Terrain:
    """Grade, banking and vertical curvature at each point of a path (see the module docstring).

    Attributes:
        grade: ``(N,)`` slope angle of the path (rad, > 0 climbing).
        bank: ``(N,)`` banking angle of the road (rad, > 0 with the left edge higher).
        kappa_v: ``(N,)`` vertical curvature of the path's height profile (1/m, > 0 in a dip,
            < 0 over a crest).
        min_load_fraction: the road must press on the car with at least this fraction of its
            weight on flat ground (keeps a margin to leaving the road over a crest).
    """

    grade: np.ndarray
    bank: np.ndarray
    kappa_v: np.ndarray
    min_load_fraction: float = 0.3

    def take(self, idx: np.ndarray) -> Terrain:
        """The terrain at the points ``idx`` (reordering for the passes)."""
        return Terrain(self.grade[idx], self.bank[idx], self.kappa_v[idx], self.min_load_fraction)

    def reversed(self) -> Terrain:
        return self.take(np.arange(len(self.grade))[::-1])

    @property
    def lateral_gravity(self) -> np.ndarray:
        """The in-plane lateral part of gravity, ``g cos(theta) sin(phi)``, at each point."""
        return GRAVITY * np.cos(self.grade) * np.sin(self.bank)

    def lateral_demand(self, v: np.ndarray, kappa: np.ndarray) -> np.ndarray:
        """In-plane lateral acceleration the tires must give at speed ``v``."""
        return v * v * kappa * np.cos(self.bank) + self.lateral_gravity

    def load(self, v: np.ndarray, kappa: np.ndarray) -> np.ndarray:
        """Normal acceleration with which the road holds the car at speed ``v``."""
        return (GRAVITY * np.cos(self.grade) * np.cos(self.bank)
                - v * v * kappa * np.sin(self.bank) + v * v * self.kappa_v)  # fmt: skip


def lateral_speed_limit(
    kappa: np.ndarray, ggv: GGV, iterations: int = 30, terrain: Terrain | None = None
) -> np.ndarray:
    """Highest speed with ``v^2 |kappa| <= a_lat_max(v)`` and ``v <= v_max`` at each point
    (with a ``terrain``: its lateral demand within ``a_lat_max(v)`` and its load above the
    minimum).

    Solved by bisection on ``v`` (vectorised), which works for any tabulated ``a_lat_max(v)``.
    """
    if terrain is None:
        k = np.abs(np.asarray(kappa, dtype=float))

        def ok_at(v: np.ndarray) -> np.ndarray:
            return v * v * k <= ggv.a_lat_max(v)
    else:
        k = np.asarray(kappa, dtype=float)
        floor = terrain.min_load_fraction * GRAVITY

        def ok_at(v: np.ndarray) -> np.ndarray:
            return (np.abs(terrain.lateral_demand(v, k)) <= ggv.a_lat_max(v)) & (terrain.load(v, k) >= floor)

    lo = np.zeros_like(k)
    hi = np.full_like(k, ggv.v_max)
    ok_hi = ok_at(hi)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        ok = ok_at(mid)
        lo = np.where(ok, mid, lo)
        hi = np.where(ok, hi, mid)
    return np.where(ok_hi, ggv.v_max, lo)


def _pass(v_cap: np.ndarray, kappa: np.ndarray, ds: np.ndarray, ggv: GGV, accel: bool,
          terrain: Terrain | None = None) -> None:  # fmt: skip
    """One forward pass in place over ``v_cap`` (the backward pass is a forward pass on reversed
    arrays with the braking limit). ``ds[i]`` is the distance from point i to point i+1."""
    grid = ggv.v_grid
    lat_t = ggv.a_lat
    long_t = ggv.a_accel if accel else ggv.a_brake
    n = len(v_cap)
    v = float(v_cap[0])
    if terrain is not None:
        lat_g = terrain.lateral_gravity.tolist()
        cos_b = np.cos(terrain.bank).tolist()
        # gravity along the path: it slows a car that climbs and speeds one that descends; in
        # the braking pass (reversed arrays, still driven forwards) it helps the brakes uphill
        along = (GRAVITY * np.sin(terrain.grade) * (-1.0 if accel else 1.0)).tolist()
    for i in range(n - 1):
        vi = v
        a_lat_max = float(np.interp(vi, grid, lat_t))
        a_long = float(np.interp(vi, grid, long_t))
        if terrain is None:
            ratio = vi * vi * abs(kappa[i]) / a_lat_max
            a = a_long * math.sqrt(1.0 - ratio * ratio) if ratio < 1.0 else 0.0
        else:
            ratio = abs(vi * vi * kappa[i] * cos_b[i] + lat_g[i]) / a_lat_max
            a = (a_long * math.sqrt(1.0 - ratio * ratio) if ratio < 1.0 else 0.0) + along[i]
        v_next = math.sqrt(max(vi * vi + 2.0 * a * ds[i], 0.0))
        cap = v_cap[i + 1]
        v = v_next if v_next < cap else cap
        v_cap[i + 1] = v


def speed_profile(
    s: np.ndarray,
    kappa: np.ndarray,
    ggv: GGV,
    closed: bool = True,
    v_start: float | None = None,
    length: float | None = None,
    terrain: Terrain | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Fastest speed profile along a path under a g-g-v limit.

    Args:
        s: ``(N,)`` increasing arc lengths (m), endpoint excluded on a closed loop.
        kappa: ``(N,)`` signed curvature (1/m).
        ggv: the g-g-v limit.
        closed: a closed loop (periodic) or an open path.
        v_start: for an open path, the speed at ``s[0]`` (default: as fast as allowed).
        length: loop length of a closed path; default ``s[-1] + (s[-1] - s[-2])`` (uniform
            spacing).
        terrain: grade, banking and vertical curvature at the points (``None``: a flat road).

    Returns:
        ``(vx, ax)``: speed (m/s) and longitudinal acceleration (m/s^2) at each point; ``ax[i]`` is
        the constant acceleration of the segment from point i to point i+1 (to point 0 for the
        last point of a closed loop).
    """
    s = np.asarray(s, dtype=float)
    if closed:
        if length is None:
            length = float(s[-1] + (s[-1] - s[-2])) if len(s) > 1 else 0.0
        return speed_profile_closed(s, kappa, ggv, length, terrain)
    return _speed_profile_open(s, np.asarray(kappa, dtype=float), ggv, v_start, terrain)


def speed_profile_closed(
    s: np.ndarray, kappa: np.ndarray, ggv: GGV, length: float, terrain: Terrain | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`speed_profile` on a closed loop of total length ``length`` (``s`` without the
    endpoint)."""
    s = np.asarray(s, dtype=float)
    kappa = np.asarray(kappa, dtype=float)
    n = len(s)
    if n < 3 or len(kappa) != n:
        raise RacelineError(f"speed profile needs >= 3 points and matching kappa, got {n}")
    ds = np.diff(np.append(s, length))
    if np.any(ds <= 0):
        bad = int(np.argmax(ds <= 0))
        raise RacelineError(f"speed profile: arc length not increasing at s = {s[bad]:.2f} m")
    v_lim = lateral_speed_limit(kappa, ggv, terrain=terrain)
    i0 = int(np.argmin(v_lim))
    order = np.roll(np.arange(n), -i0)
    # Unrolled loop: points i0, i0+1, ..., i0-1, i0 (n + 1 points).
    idx = np.append(order, i0)
    k_u = kappa[idx]
    ds_u = ds[order]
    cap = v_lim[idx].copy()
    t_u = None if terrain is None else terrain.take(idx)
    _pass(cap, k_u, ds_u, ggv, accel=True, terrain=t_u)
    # Backward: reverse the unrolled arrays; segment j of the reversed path is segment
    # n - 1 - j of the forward one.
    rev = cap[::-1].copy()
    _pass(rev, k_u[::-1], ds_u[::-1], ggv, accel=False, terrain=None if t_u is None else t_u.reversed())
    v_u = rev[::-1]
    v = np.empty(n)
    v[order] = v_u[:-1]
    v[i0] = min(v_u[0], v_u[-1])
    v_next = np.roll(v, -1)
    ax = (v_next**2 - v**2) / (2.0 * ds)
    return v, ax


def _speed_profile_open(
    s: np.ndarray, kappa: np.ndarray, ggv: GGV, v_start: float | None, terrain: Terrain | None = None
) -> tuple[np.ndarray, np.ndarray]:
    n = len(s)
    if n < 2 or len(kappa) != n:
        raise RacelineError(f"speed profile needs >= 2 points and matching kappa, got {n}")
    ds = np.diff(s)
    if np.any(ds <= 0):
        bad = int(np.argmax(ds <= 0))
        raise RacelineError(f"speed profile: arc length not increasing at s = {s[bad]:.2f} m")
    cap = lateral_speed_limit(kappa, ggv, terrain=terrain)
    if v_start is not None:
        cap[0] = min(cap[0], float(v_start))
    _pass(cap, kappa, ds, ggv, accel=True, terrain=terrain)
    rev = cap[::-1].copy()
    _pass(rev, kappa[::-1], ds[::-1], ggv, accel=False, terrain=None if terrain is None else terrain.reversed())
    v = rev[::-1]
    ax = np.append((v[1:] ** 2 - v[:-1] ** 2) / (2.0 * ds), 0.0)
    return v, ax


def lap_time(s: np.ndarray, vx: np.ndarray, length: float | None = None) -> float:
    """Time to drive the path at speeds ``vx`` (constant acceleration between points).

    Args:
        s: ``(N,)`` arc lengths (endpoint excluded on a closed loop).
        vx: ``(N,)`` speeds (m/s), all positive.
        length: loop length for a closed path (adds the closing segment ``N-1 -> 0``); ``None``
            for an open path.
    """
    s = np.asarray(s, dtype=float)
    v = np.asarray(vx, dtype=float)
    if np.any(v <= 0):
        bad = int(np.argmax(v <= 0))
        raise RacelineError(f"lap time: speed not positive at s = {s[bad]:.2f} m")
    if length is None:
        ds = np.diff(s)
        return float(np.sum(2.0 * ds / (v[:-1] + v[1:])))
    ds = np.diff(np.append(s, length))
    return float(np.sum(2.0 * ds / (v + np.roll(v, -1))))
