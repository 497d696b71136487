"""The :class:`Track`: a closed centerline as a periodic arc-length spline with widths.

Conventions (used everywhere in mjrace):

* ``s`` is arc length along the centerline in metres, ``0 <= s < length``, increasing in the
  driving direction. ``s = 0`` is the start/finish line.
* ``psi(s)`` is the heading of the centerline tangent, measured counter-clockwise from the world
  +x axis, in radians.
* ``kappa(s) = dpsi/ds`` is the signed curvature: positive in a left (counter-clockwise) turn.
* The normal ``n(s) = (-sin psi, cos psi)`` points to the **left** of the driving direction.
* The lateral offset ``e`` is **positive to the left**: ``p = c(s) + e n(s)``. The usable road is
  ``-w_right(s) <= e <= w_left(s)``.
* ``direction`` is ``"ccw"`` when the centerline encloses its area counter-clockwise (mostly left
  turns) and ``"cw"`` otherwise.

A track may also carry an elevation ``z(s)`` (metres) and a banking angle ``bank(s)`` (radians,
positive when the left edge is higher than the right edge).
"""

from __future__ import annotations

import bisect
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

from mjrace.errors import TrackError


@dataclass(frozen=True)
class TrackSampling:
    """Resolution of the internal representation of a :class:`Track`.

    Attributes:
        spline_step_m: target spacing of the knots of the arc-length spline, in metres.
        lookup_step_m: spacing of the dense polyline used for nearest-point queries; the Frenet
            projection is then refined with Newton steps on the spline, so this only needs to be
            fine enough to pick the right segment.
        newton_steps: Newton refinement steps of the (x, y) -> (s, e) projection.
        hint_window_m: with an ``s_hint``, the nearest point is searched within this arc length
            either side of the hint (a car moves far less than this in one control step).
    """

    spline_step_m: float = 0.5
    lookup_step_m: float = 0.25
    newton_steps: int = 2
    hint_window_m: float = 15.0


class _UniformSpline:
    """Fast evaluation of a periodic cubic spline on uniformly spaced knots.

    ``scipy``'s ``CubicSpline.__call__`` costs tens of microseconds per call even for one point
    (argument checks and a knot search); with uniform knots the interval index is a
    multiplication, and the step loop (Frenet projection, observations) calls this many times per
    control step. Arguments must already be wrapped into ``[0, period)``.
    """

    def __init__(self, spline: CubicSpline, step: float) -> None:
        c = np.asarray(spline.c)  # (4, n_intervals, dims)
        self._c0, self._c1, self._c2, self._c3 = c[0], c[1], c[2], c[3]
        self._x = np.asarray(spline.x)[:-1]
        self._inv_h = 1.0 / step
        self._last = len(self._x) - 1
        self.step = step
        # Per-interval coefficients as Python floats for the scalar path (one car, one point).
        self.rows = np.concatenate([c[0], c[1], c[2], c[3]], axis=1).tolist()
        self.knots = self._x.tolist()

    def _locate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        idx = np.minimum((s * self._inv_h).astype(np.intp), self._last)
        return idx, (s - self._x[idx])[..., None]

    def __call__(self, s: np.ndarray | float, nu: int = 0) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        idx, t = self._locate(s)
        c0, c1, c2 = self._c0[idx], self._c1[idx], self._c2[idx]
        if nu == 0:
            return ((c0 * t + c1) * t + c2) * t + self._c3[idx]
        if nu == 1:
            return (3.0 * c0 * t + 2.0 * c1) * t + c2
        if nu == 2:
            return 6.0 * c0 * t + 2.0 * c1
        raise ValueError(f"derivative order must be 0, 1 or 2, got {nu}")

    def all(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Value, first and second derivative at ``s`` (one interval search)."""
        idx, t = self._locate(np.asarray(s, dtype=float))
        c0, c1, c2 = self._c0[idx], self._c1[idx], self._c2[idx]
        val = ((c0 * t + c1) * t + c2) * t + self._c3[idx]
        d1 = (3.0 * c0 * t + 2.0 * c1) * t + c2
        d2 = 6.0 * c0 * t + 2.0 * c1
        return val, d1, d2


class _PiecewiseCubic:
    """Value and slope of a scipy ``CubicSpline`` from its coefficients (no argument checks:
    the scalar-sized fast path of :meth:`Track.surface_frames`)."""

    def __init__(self, spline: CubicSpline) -> None:
        self._x = np.asarray(spline.x, dtype=float)
        self._c = np.asarray(spline.c, dtype=float).reshape(4, -1)
        self._last = self._c.shape[1] - 1
        self._knots = self._x.tolist()
        self._rows = self._c.T.tolist()

    def at(self, s: float) -> tuple[float, float]:
        """:meth:`value_slope` of one point, in scalar ``math``."""
        i = min(max(bisect.bisect_right(self._knots, s) - 1, 0), self._last)
        c0, c1, c2, c3 = self._rows[i]
        t = s - self._knots[i]
        return ((c0 * t + c1) * t + c2) * t + c3, (3.0 * c0 * t + 2.0 * c1) * t + c2

    def value_slope(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        i = np.clip(np.searchsorted(self._x, s, side="right") - 1, 0, self._last)
        t = s - self._x[i]
        c0, c1, c2, c3 = self._c[0, i], self._c[1, i], self._c[2, i], self._c[3, i]
        return ((c0 * t + c1) * t + c2) * t + c3, (3.0 * c0 * t + 2.0 * c1) * t + c2


def _periodic_spline(s: np.ndarray, values: np.ndarray, period: float) -> CubicSpline:
    """Periodic cubic spline through ``values`` at ``s`` (the first value is repeated at period)."""
    knots = np.append(s, period)
    vals = np.concatenate([values, values[:1]], axis=0)
    return CubicSpline(knots, vals, bc_type="periodic", axis=0)


class Track:
    """A closed racing track: centerline, widths and optional elevation and banking.

    Args:
        xy: ``(N, 2)`` centerline points in driving order; the loop is closed implicitly (the last
            point must not repeat the first; if it does it is dropped).
        w_right: width from the centerline to the right boundary, scalar or ``(N,)``, metres.
        w_left: width from the centerline to the left boundary, scalar or ``(N,)``, metres.
        z: optional elevation at each point, ``(N,)`` metres.
        bank: optional banking angle at each point, ``(N,)`` radians (positive: left edge higher).
        name: a human-readable name.
        sampling: resolution of the internal representation.

    Raises:
        TrackError: fewer than 4 points, non-finite values, non-positive widths or duplicate
            consecutive points.
    """

    def __init__(
        self,
        xy: np.ndarray | Sequence[Sequence[float]],
        w_right: float | np.ndarray,
        w_left: float | np.ndarray,
        z: np.ndarray | None = None,
        bank: np.ndarray | None = None,
        name: str = "track",
        sampling: TrackSampling | None = None,
    ) -> None:
        self.name = name
        self.sampling = sampling or TrackSampling()
        #: What an importer changed to make the file a valid track (e.g. narrowed widths).
        self.import_notes: list[str] = []
        pts = np.asarray(xy, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise TrackError(f"track {name!r}: centerline must have shape (N, 2), got {pts.shape}")
        n = len(pts)
        wr = np.broadcast_to(np.asarray(w_right, dtype=float), (n,)).copy()
        wl = np.broadcast_to(np.asarray(w_left, dtype=float), (n,)).copy()
        zz = None if z is None else np.broadcast_to(np.asarray(z, dtype=float), (n,)).copy()
        bb = None if bank is None else np.broadcast_to(np.asarray(bank, dtype=float), (n,)).copy()
        if n >= 2 and np.allclose(pts[0], pts[-1]):
            pts, wr, wl = pts[:-1], wr[:-1], wl[:-1]
            zz = None if zz is None else zz[:-1]
            bb = None if bb is None else bb[:-1]
            n -= 1
        if n < 4:
            raise TrackError(f"track {name!r}: needs at least 4 centerline points, got {n}")
        for label, arr in (("x/y", pts), ("w_right", wr), ("w_left", wl), ("z", zz), ("bank", bb)):
            if arr is not None and not np.all(np.isfinite(arr)):
                bad = int(np.argwhere(~np.isfinite(np.atleast_2d(arr.T).T))[0][0])
                raise TrackError(f"track {name!r}: non-finite {label} at point {bad}")
        for label, arr in (("w_right", wr), ("w_left", wl)):
            if np.any(arr <= 0):
                bad = int(np.argmax(arr <= 0))
                raise TrackError(
                    f"track {name!r}: {label} must be positive, got {arr[bad]:g} at point {bad}"
                )
        seg = np.linalg.norm(np.diff(np.vstack([pts, pts[:1]]), axis=0), axis=1)
        if np.any(seg < 1e-9):
            bad = int(np.argmax(seg < 1e-9))
            raise TrackError(
                f"track {name!r}: duplicate consecutive points at {bad} and {(bad + 1) % n}"
            )
        self.points = pts
        self._build(pts, wr, wl, zz, bb, seg)

    # ------------------------------------------------------------------ construction
    def _build(self, pts, wr, wl, zz, bb, seg) -> None:
        # 1) chord-length periodic spline through the input points.
        u = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
        period_u = float(seg.sum())
        chord = _periodic_spline(u, pts, period_u)
        # 2) true arc length of that spline by dense sampling (Simpson on a fine grid).
        m = max(2000, int(period_u / 0.05))
        ud = np.linspace(0.0, period_u, m + 1)
        speed = np.linalg.norm(chord(ud, 1), axis=1)
        ds = (speed[:-1] + speed[1:]) * 0.5 * np.diff(ud)
        s_of_u = np.concatenate([[0.0], np.cumsum(ds)])
        length = float(s_of_u[-1])
        # 3) re-parametrise by arc length on a uniform grid.
        nk = max(16, int(np.ceil(length / self.sampling.spline_step_m)))
        s_knots = np.linspace(0.0, length, nk, endpoint=False)
        u_knots = np.interp(s_knots, s_of_u, ud)
        xy_knots = chord(u_knots)
        self.length = length
        self._xy = _UniformSpline(_periodic_spline(s_knots, xy_knots, length), length / nk)
        # Per-point quantities at the input points' arc length.
        s_pts = np.interp(u, ud, s_of_u)
        self.s_points = s_pts
        self._w_s = s_pts
        self._wr = wr
        self._wl = wl
        # plain lists for the scalar width lookup of the control loop (:meth:`widths_at`)
        self._w_s_list = np.append(s_pts, length).tolist()
        self._wl_list = np.append(wl, wl[0]).tolist()
        self._wr_list = np.append(wr, wr[0]).tolist()
        self._z = None if zz is None else _periodic_spline(s_pts, zz, length)
        self._bank = None if bb is None else _periodic_spline(s_pts, bb, length)
        # Dense lookup polyline for nearest-point queries.
        nl = max(64, int(np.ceil(length / self.sampling.lookup_step_m)))
        self._s_lookup = np.linspace(0.0, length, nl, endpoint=False)
        self._xy_lookup = self._xy(self._s_lookup)
        self._kdtree = cKDTree(self._xy_lookup)
        self._along: tuple[float, np.ndarray] | None = None  # (tolerance, lookup headings), lazily
        area = 0.5 * np.sum(pts[:, 0] * np.roll(pts[:, 1], -1) - np.roll(pts[:, 0], -1) * pts[:, 1])
        self.direction = "ccw" if area > 0 else "cw"

    # ------------------------------------------------------------------ geometry along s
    def wrap(self, s: np.ndarray | float) -> np.ndarray:
        """Arc length wrapped into ``[0, length)``."""
        return np.mod(s, self.length)

    def xy(self, s: np.ndarray | float) -> np.ndarray:
        """Centerline position ``(..., 2)`` at arc length ``s``."""
        return self._xy(self.wrap(s))

    def tangent(self, s: np.ndarray | float) -> np.ndarray:
        """Unit tangent ``(..., 2)`` in the driving direction."""
        d = self._xy(self.wrap(s), 1)
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def normal(self, s: np.ndarray | float) -> np.ndarray:
        """Unit normal ``(..., 2)`` pointing to the left of the driving direction."""
        t = self.tangent(s)
        return np.stack([-t[..., 1], t[..., 0]], axis=-1)

    def heading(self, s: np.ndarray | float) -> np.ndarray:
        """Heading ``psi(s)`` of the tangent, radians counter-clockwise from +x."""
        d = self._xy(self.wrap(s), 1)
        return np.arctan2(d[..., 1], d[..., 0])

    def curvature(self, s: np.ndarray | float) -> np.ndarray:
        """Signed curvature ``kappa(s)`` in 1/m, positive in a left turn."""
        ss = self.wrap(s)
        d1 = self._xy(ss, 1)
        d2 = self._xy(ss, 2)
        cross = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
        return cross / np.linalg.norm(d1, axis=-1) ** 3

    def _periodic_interp(self, s, values) -> np.ndarray:
        sp = np.append(self._w_s, self.length)
        vp = np.append(values, values[0])
        return np.interp(self.wrap(s), sp, vp)

    def width_left(self, s: np.ndarray | float) -> np.ndarray:
        """Distance from the centerline to the left boundary at ``s`` (piecewise linear)."""
        return self._periodic_interp(s, self._wl)

    def width_right(self, s: np.ndarray | float) -> np.ndarray:
        """Distance from the centerline to the right boundary at ``s`` (piecewise linear)."""
        return self._periodic_interp(s, self._wr)

    def widths_at(self, s: float) -> tuple[float, float]:
        """``(width_left, width_right)`` at one arc length (scalar fast path of the same
        piecewise-linear interpolation as :meth:`width_left` / :meth:`width_right`)."""
        sp = self._w_s_list
        s = s % self.length
        k = min(max(bisect.bisect_right(sp, s) - 1, 0), len(sp) - 2)
        s0, s1 = sp[k], sp[k + 1]
        f = (s - s0) / (s1 - s0) if s1 > s0 else 0.0
        wl, wr = self._wl_list, self._wr_list
        return wl[k] + f * (wl[k + 1] - wl[k]), wr[k] + f * (wr[k + 1] - wr[k])

    def elevation(self, s: np.ndarray | float) -> np.ndarray:
        """Elevation ``z(s)`` in metres (zero on a flat track)."""
        if self._z is None:
            return np.zeros(np.shape(s))
        return self._z(self.wrap(s))

    def banking(self, s: np.ndarray | float) -> np.ndarray:
        """Banking angle at ``s`` in radians (zero on a flat track)."""
        if self._bank is None:
            return np.zeros(np.shape(s))
        return self._bank(self.wrap(s))

    def surface_frames(self, s: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Road surface points ``(n, 3)`` at Frenet ``(s, e)`` and the surface's unit normals
        there (pointing up).

        The surface is ``p(s, e) = (xy(s) + e n(s), z(s) + e tan bank(s))``, the one the MJCF
        road is built from (:func:`~mjrace.tracks.mjcf_geometry.surface_points`); its normal is
        the cross product of the exact partial derivatives, along the road
        ``(t (1 - kappa e), z' + e bank' / cos^2 bank)`` and across it ``(n, tan bank)``. For a
        few points at a time (the cars' wheels every control step): one interval search per
        spline on their coefficients, no spline calls."""
        s = self.wrap(np.atleast_1d(np.asarray(s, dtype=float)))
        e = np.atleast_1d(np.asarray(e, dtype=float))
        c, d1, d2 = self._xy.all(s)
        speed = np.hypot(d1[:, 0], d1[:, 1])
        tx, ty = d1[:, 0] / speed, d1[:, 1] / speed
        kappa = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / speed**3
        zero = np.zeros_like(s)
        z, dz = self._surface_z.value_slope(s) if self._z is not None else (zero, zero)
        tb = dtb = zero
        if self._bank is not None:
            b, db = self._surface_bank.value_slope(s)
            tb, dtb = np.tan(b), db / np.cos(b) ** 2
        points = np.stack([c[:, 0] - e * ty, c[:, 1] + e * tx, z + e * tb], axis=1)
        stretch = 1.0 - kappa * e
        along = np.stack([tx * stretch, ty * stretch, dz + e * dtb], axis=1)
        across = np.stack([-ty, tx, tb], axis=1)
        normal = np.cross(along, across)
        return points, normal / np.linalg.norm(normal, axis=1, keepdims=True)

    def surface_frame(self, s: float, e: float) -> tuple[float, float, float, float, float, float]:
        """:meth:`surface_frames` of one point in scalar ``math``: ``(x, y, z, nx, ny, nz)``
        (the control loop's path, a few microseconds, for each wheel of each car)."""
        sp = self._xy
        s = s % self.length
        i = min(int(s * sp._inv_h), sp._last)
        ax, ay, bx, by, cx, cy, dx, dy = sp.rows[i]
        t = s - sp.knots[i]
        px = ((ax * t + bx) * t + cx) * t + dx
        py = ((ay * t + by) * t + cy) * t + dy
        vx = (3.0 * ax * t + 2.0 * bx) * t + cx
        vy = (3.0 * ay * t + 2.0 * by) * t + cy
        wx, wy = 6.0 * ax * t + 2.0 * bx, 6.0 * ay * t + 2.0 * by
        speed = math.hypot(vx, vy)
        tx, ty = vx / speed, vy / speed
        kappa = (vx * wy - vy * wx) / (speed * speed * speed)
        z = dz = tb = dtb = 0.0
        if self._z is not None:
            z, dz = self._surface_z.at(s)
        if self._bank is not None:
            b, db = self._surface_bank.at(s)
            tb = math.tan(b)
            cb = math.cos(b)
            dtb = db / (cb * cb)
        stretch = 1.0 - kappa * e
        ux, uy, uz = tx * stretch, ty * stretch, dz + e * dtb  # along the road
        # across the road: (-ty, tx, tb); normal = along x across
        nx = uy * tb - uz * tx
        ny = -uz * ty - ux * tb
        nz = ux * tx + uy * ty
        norm = math.sqrt(nx * nx + ny * ny + nz * nz)
        return px - e * ty, py + e * tx, z + e * tb, nx / norm, ny / norm, nz / norm

    @functools.cached_property
    def _surface_z(self) -> _PiecewiseCubic:
        return _PiecewiseCubic(self._z)

    @functools.cached_property
    def _surface_bank(self) -> _PiecewiseCubic:
        return _PiecewiseCubic(self._bank)

    @property
    def is_flat(self) -> bool:
        """True when the track has neither elevation nor banking."""
        return self._z is None and self._bank is None

    @property
    def has_elevation(self) -> bool:
        return self._z is not None

    @property
    def has_banking(self) -> bool:
        return self._bank is not None

    @property
    def widths_at_points(self) -> tuple[np.ndarray, np.ndarray]:
        """``(w_right, w_left)`` at the input points."""
        return self._wr.copy(), self._wl.copy()

    # ------------------------------------------------------------------ Frenet frame
    def to_cartesian(self, s: np.ndarray | float, e: np.ndarray | float) -> np.ndarray:
        """Frenet ``(s, e)`` to world ``(x, y)``; ``e`` positive to the left. Returns ``(..., 2)``."""
        s = np.asarray(s, dtype=float)
        e = np.asarray(e, dtype=float)
        return self.xy(s) + e[..., None] * self.normal(s)

    def to_frenet(
        self, xy: np.ndarray | Sequence[float], s_hint: np.ndarray | float | None = None,
        yaw: np.ndarray | float | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """World ``(x, y)`` to Frenet ``(s, e)`` by projection onto the centerline.

        Vectorised over leading dimensions of ``xy`` (shape ``(..., 2)``). The nearest point of a
        dense polyline is found with a KD-tree and refined by Newton steps on the spline, which
        gives sub-millimetre accuracy. ``s_hint`` (same leading shape) restricts the search to
        ``sampling.hint_window_m`` either side of the hint, which is faster and disambiguates
        points near places
        where two parts of the track come close. Without a hint, ``yaw`` (a heading per point,
        radians) picks, among the parts of the track that pass within half the track's mean
        width of the nearest one, the one running most nearly along it: at a crossing (a
        bridge) or a hairpin the nearest centerline point can be on the other branch.

        Returns:
            ``(s, e)`` with ``s`` in ``[0, length)`` and ``e`` positive to the left.
        """
        p = np.asarray(xy, dtype=float)
        lead = p.shape[:-1]
        p2 = p.reshape(-1, 2)
        if s_hint is None and yaw is not None:
            s = self._nearest_along(p2, np.broadcast_to(np.asarray(yaw, dtype=float), lead).reshape(-1))
        elif s_hint is None:
            _, idx = self._kdtree.query(p2)
            s = self._s_lookup[idx]
        else:
            s = self._nearest_near_hint(p2, np.broadcast_to(s_hint, lead).reshape(-1))
        px, py = p2[:, 0], p2[:, 1]
        lim = self.sampling.lookup_step_m
        for _ in range(self.sampling.newton_steps):
            c, d1, d2 = self._xy.all(s)
            rx, ry = c[:, 0] - px, c[:, 1] - py
            g = rx * d1[:, 0] + ry * d1[:, 1]
            h = d1[:, 0] ** 2 + d1[:, 1] ** 2 + rx * d2[:, 0] + ry * d2[:, 1]
            step = np.clip(g / np.maximum(h, 1e-6), -lim, lim)
            s = np.mod(s - step, self.length)
        c, t, _ = self._xy.all(s)
        tn = np.hypot(t[:, 0], t[:, 1])
        e = (t[:, 0] * (py - c[:, 1]) - t[:, 1] * (px - c[:, 0])) / tn
        return s.reshape(lead), e.reshape(lead)

    def project_near(self, x: float, y: float, s_hint: float) -> tuple[float, float]:
        """Frenet ``(s, e)`` of one point near ``s_hint``: scalar Newton steps from the hint.

        The fast path of the control loop (a few microseconds): a car moves well under a metre per
        control step, so Newton's method started at the previous ``s`` converges in two or three
        iterations. When it does not (a jump, a far hint), it falls back to :meth:`to_frenet`.
        """
        sp = self._xy
        rows, inv_h, last, knots = sp.rows, sp._inv_h, sp._last, sp.knots
        L = self.length
        s = s_hint % L
        for _ in range(self.sampling.newton_steps + 3):
            i = min(int(s * inv_h), last)
            ax, ay, bx, by, cx, cy, dx, dy = rows[i]
            t = s - knots[i]
            px = ((ax * t + bx) * t + cx) * t + dx
            py = ((ay * t + by) * t + cy) * t + dy
            tx = (3.0 * ax * t + 2.0 * bx) * t + cx
            ty = (3.0 * ay * t + 2.0 * by) * t + cy
            rx, ry = px - x, py - y
            g = rx * tx + ry * ty
            h = tx * tx + ty * ty + rx * (6.0 * ax * t + 2.0 * bx) + ry * (6.0 * ay * t + 2.0 * by)
            step = g / h if h > 1e-6 else g
            if abs(step) > 2.0:
                break
            s = (s - step) % L
            if abs(step) < 1e-7:
                tn = math.hypot(tx, ty)
                return s, (tx * (y - py) - ty * (x - px)) / tn
        else:
            i = min(int(s * inv_h), last)
            ax, ay, bx, by, cx, cy, dx, dy = rows[i]
            t = s - knots[i]
            px = ((ax * t + bx) * t + cx) * t + dx
            py = ((ay * t + by) * t + cy) * t + dy
            tx = (3.0 * ax * t + 2.0 * bx) * t + cx
            ty = (3.0 * ay * t + 2.0 * by) * t + cy
            return s, (tx * (y - py) - ty * (x - px)) / math.hypot(tx, ty)
        ss, ee = self.to_frenet(np.array([x, y]), s_hint=np.array(s_hint))
        return float(ss), float(ee)

    def heading_curvature_at(self, s: float) -> tuple[float, float]:
        """Heading ``psi`` and curvature ``kappa`` at one arc length (scalar fast path)."""
        sp = self._xy
        s = s % self.length
        i = min(int(s * sp._inv_h), sp._last)
        ax, ay, bx, by, cx, cy, _, _ = sp.rows[i]
        t = s - sp.knots[i]
        tx = (3.0 * ax * t + 2.0 * bx) * t + cx
        ty = (3.0 * ay * t + 2.0 * by) * t + cy
        ux = 6.0 * ax * t + 2.0 * bx
        uy = 6.0 * ay * t + 2.0 * by
        n2 = tx * tx + ty * ty
        return math.atan2(ty, tx), (tx * uy - ty * ux) / (n2 * math.sqrt(n2))

    def _nearest_along(self, p2: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """Lookup ``s`` of the nearest centerline point running along ``yaw`` (see to_frenet)."""
        along = getattr(self, "_along", None)
        if along is None:  # on first use (and for tracks pickled before it)
            wl, wr = self.widths_at_points
            along = self._along = (0.25 * float(np.mean(wl + wr)), self.heading(self._s_lookup))
        tol, heading = along
        dist, _ = self._kdtree.query(p2)
        found = self._kdtree.query_ball_point(p2, dist + tol, return_sorted=True)
        counts = np.fromiter((len(f) for f in found), dtype=int, count=len(p2))
        idx = np.concatenate([np.asarray(f, dtype=int) for f in found])
        point = np.repeat(np.arange(len(p2)), counts)
        mis = np.abs(np.angle(np.exp(1j * (yaw[point] - heading[idx]))))
        # per point, the best-aligned candidate (the first of equals, in the search's order)
        order = np.lexsort((np.arange(len(idx)), mis, point))
        best = order[np.searchsorted(point[order], np.arange(len(p2)))]
        # the nearest point of that branch (the heading picked the branch, not the point)
        return self._nearest_near_hint(p2, self._s_lookup[idx[best]])

    def _nearest_near_hint(self, p2: np.ndarray, hint: np.ndarray) -> np.ndarray:
        n = len(self._s_lookup)
        span = min(n // 2, max(4, int(np.ceil(self.sampling.hint_window_m / self.length * n))))
        i0 = np.round(self.wrap(hint) / self.length * n).astype(int)
        offs = np.arange(-span, span + 1)
        idx = (i0[:, None] + offs[None, :]) % n
        q = self._xy_lookup[idx]
        d = (q[..., 0] - p2[:, None, 0]) ** 2 + (q[..., 1] - p2[:, None, 1]) ** 2
        return self._s_lookup[idx[np.arange(len(p2)), np.argmin(d, axis=1)]]

    def progress_delta(self, s_new: np.ndarray | float, s_old: np.ndarray | float) -> np.ndarray:
        """Signed arc length from ``s_old`` to ``s_new`` taking the short way round the loop."""
        d = np.asarray(s_new) - np.asarray(s_old)
        return (d + 0.5 * self.length) % self.length - 0.5 * self.length

    # ------------------------------------------------------------------ sampling helpers
    def sample(self, step_m: float) -> np.ndarray:
        """Arc lengths of about ``step_m`` spacing covering the loop (endpoint excluded)."""
        n = max(4, int(np.ceil(self.length / step_m)))
        return np.linspace(0.0, self.length, n, endpoint=False)

    def boundaries(self, step_m: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
        """Left and right boundary polylines ``(M, 2)`` sampled every ``step_m``."""
        s = self.sample(step_m)
        c = self.xy(s)
        n = self.normal(s)
        left = c + self.width_left(s)[:, None] * n
        right = c - self.width_right(s)[:, None] * n
        return left, right

    def min_radius(self, step_m: float = 0.25) -> float:
        """Smallest radius of curvature of the centerline (metres)."""
        k = np.abs(self.curvature(self.sample(step_m)))
        return float(1.0 / max(k.max(), 1e-12))

    def scaled(self, factor: float) -> Track:
        """A copy scaled by ``factor`` (positions, widths and elevation; banking unchanged)."""
        if not np.isfinite(factor) or factor <= 0:
            raise TrackError(f"scale factor must be positive and finite, got {factor}")
        return Track(
            self.points * factor,
            self._wr * factor,
            self._wl * factor,
            z=None if self._z is None else self.elevation(self.s_points) * factor,
            bank=None if self._bank is None else self.banking(self.s_points),
            name=self.name,
            sampling=self.sampling,
        )

    def __repr__(self) -> str:
        return (
            f"Track({self.name!r}, length={self.length:.1f} m, direction={self.direction}, "
            f"points={len(self.points)})"
        )
