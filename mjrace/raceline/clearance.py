"""How close a line comes to the track boundaries, measured densely, and the corrective
iteration that keeps the racing line ``width / 2`` from each boundary *between* the optimiser's
points, not only at them.

The QP bounds the offsets at its samples only. Between two samples the line is the spline
through the sample points, and three things the bounds do not see bring it closer to a
boundary: the widths are piecewise linear with kinks at the track's own points, which fall
between samples (on the real tracks a kink between two 3 m samples let the line come to 0.11 m
of a boundary for a width of 0.5 m); the spline bulges beyond the chord by about ``e'' h^2 / 8``
(``h`` the sample step, ``e''`` the second derivative of the offset, largest at an apex); and
the Euclidean distance to a boundary whose width changes along ``s`` is shorter than the gap
along the centerline normal. So the line is checked: it is sampled every
``clearance_check_step_m`` along its own arc length, the distance of each sample to the left and
right boundary polylines (sampled as finely, and at the track's points) is measured, and where a
sample is closer than ``width / 2`` by more than ``clearance_tolerance_m`` the two offsets of
the interval it lies in must move away from that boundary by the shortfall (their bound on that
side is tightened) and the QP is solved again from the current line. One to three rounds on the
real tracks. Tightening only where the line is short costs less lap time than raising every
bound a priori where the widths narrow between samples (tried: up to 0.9 % slower on a track
with noisy widths, no better clearance).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from mjrace.errors import RacelineError
from mjrace.raceline.config import RacelineConfig
from mjrace.raceline.mincurv import Corridor
from mjrace.tracks.track import Track

#: Nearest boundary vertices whose adjacent segments are searched for the nearest point.
NEAREST_VERTICES = 8


@dataclass
class Clearance:
    """Distances of the samples of a line to the two boundaries.

    Attributes:
        s: ``(M,)`` centerline arc length of each sample (m).
        e: ``(M,)`` lateral offset of each sample from the centerline (m, > 0 left).
        left: ``(M,)`` distance to the left boundary (m), negative where the sample is outside.
        right: ``(M,)`` distance to the right boundary (m), negative where it is outside.
    """

    s: np.ndarray
    e: np.ndarray
    left: np.ndarray
    right: np.ndarray

    @property
    def min_left(self) -> float:
        """Smallest distance to the left boundary (m)."""
        return float(np.min(self.left))

    @property
    def min_right(self) -> float:
        """Smallest distance to the right boundary (m)."""
        return float(np.min(self.right))

    @property
    def min(self) -> float:
        """Smallest distance to either boundary (m)."""
        return min(self.min_left, self.min_right)


def boundary_polylines(track: Track, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Closed left and right boundary polylines sampled every ``step`` metres and at the track's
    own points (where the piecewise-linear widths have their kinks)."""
    n = max(8, int(np.ceil(track.length / step)))
    s = np.union1d(np.linspace(0.0, track.length, n, endpoint=False), track.s_points)
    c, nrm = track.xy(s), track.normal(s)
    left = c + track.width_left(s)[:, None] * nrm
    right = c - track.width_right(s)[:, None] * nrm
    return left, right


def _distance_to_polyline(
    points: np.ndarray, poly: np.ndarray, near: float, fallback: np.ndarray
) -> np.ndarray:
    """Distance of each point to the closed polyline ``poly``.

    To the nearest segment for the points with a vertex closer than ``near`` plus the longest
    segment: their nearest point lies on a segment next to one of their
    :data:`NEAREST_VERTICES` nearest vertices (unless the polyline folds back on itself within
    that distance). The other points are farther than ``near`` from
    the polyline and get ``fallback`` (an upper bound: the gap along the centerline normal).
    """
    m = len(poly)
    tree = cKDTree(poly)
    h = float(np.max(np.linalg.norm(np.roll(poly, -1, axis=0) - poly, axis=1)))
    k = min(NEAREST_VERTICES, m)
    d_vertex, idx = tree.query(points, k=k, distance_upper_bound=near + h)
    d_vertex = np.asarray(d_vertex).reshape(len(points), k)
    idx = np.asarray(idx).reshape(len(points), k)
    out = np.array(fallback, dtype=float)
    close = np.flatnonzero(np.isfinite(d_vertex[:, 0]))
    if len(close) == 0:
        return out
    q = points[close]
    # vertices beyond the bound come back as index m: use the nearest one in their place
    idx = idx[close]
    idx = np.where(idx < m, idx, idx[:, :1])
    starts = np.concatenate([idx, (idx - 1) % m], axis=1)
    a = poly[starts]
    ab = poly[(starts + 1) % m] - a
    ap = q[:, None, :] - a
    dot = np.einsum("pkd,pkd->pk", ap, ab) / np.maximum(np.einsum("pkd,pkd->pk", ab, ab), 1e-300)
    d = ap - np.clip(dot, 0.0, 1.0)[..., None] * ab
    out[close] = np.sqrt(np.min(np.einsum("pkd,pkd->pk", d, d), axis=1))
    return out


def points_clearance(
    track: Track, xy: np.ndarray, step: float = 0.1, near: float = np.inf
) -> Clearance:
    """Distances of the points ``xy`` (``(M, 2)``) to the boundaries of ``track``, whose
    polylines are sampled every ``step`` metres (and at the track's points).

    Distances up to ``near`` are measured (Euclidean, to the nearest boundary segment); points
    farther from a boundary get their gap to it along the centerline normal, which is never
    shorter. The default measures every point.
    """
    pts = np.asarray(xy, dtype=float).reshape(-1, 2)
    left, right = boundary_polylines(track, step)
    s, e = track.to_frenet(pts)
    gap_l = track.width_left(s) - e
    gap_r = track.width_right(s) + e
    dl = _distance_to_polyline(pts, left, near, np.abs(gap_l))
    dr = _distance_to_polyline(pts, right, near, np.abs(gap_r))
    return Clearance(s, e, np.where(gap_l < 0, -dl, dl), np.where(gap_r < 0, -dr, dr))


def path_clearance(
    track: Track, path: Track, step: float = 0.1, near: float = np.inf
) -> Clearance:
    """:func:`points_clearance` of a closed line (a :class:`Track` through its points, e.g.
    ``Raceline.path``) sampled every ``step`` metres along its own arc length."""
    return points_clearance(track, path.xy(path.sample(step)), step, near)


def tighten_corridor(
    corr: Corridor, clear: Clearance, alpha: np.ndarray, tolerance: float
) -> tuple[int, float]:
    """Where a sample of ``clear`` is closer than ``width/2 - tolerance`` to a boundary, require
    the two offsets of the interval it lies in to move away from that boundary by the shortfall:
    the bound on that side becomes at least ``alpha +- shortfall``. Returns the number of bounds
    moved and the largest shortfall (m).

    Raises:
        RacelineError: the tightened corridor is empty somewhere (names the place).
    """
    n = len(corr.s)
    half = 0.5 * corr.width
    moved = 0
    worst = 0.0
    for dist, sign in ((clear.left, -1.0), (clear.right, 1.0)):
        short = half - dist
        bad = short > tolerance
        if not np.any(bad):
            continue
        worst = max(worst, float(np.max(short[bad])))
        i0 = np.floor(np.mod(clear.s[bad], n * corr.step) / corr.step).astype(int) % n
        need = np.zeros(n)
        for i in (i0, (i0 + 1) % n):
            np.maximum.at(need, i, short[bad])
        hit = need > 0
        if sign > 0:
            corr.lb[hit] = np.maximum(corr.lb[hit], alpha[hit] + need[hit])
        else:
            corr.ub[hit] = np.minimum(corr.ub[hit], alpha[hit] - need[hit])
        moved += int(np.count_nonzero(hit))
    empty = corr.lb > corr.ub
    if np.any(empty):
        i = int(np.argmax(corr.lb - corr.ub))
        raise RacelineError(
            f"the line cannot keep {corr.width:.3g} m clear of the boundaries near s = "
            f"{corr.s[i]:.1f} m: the distance to the boundaries there (not along the centerline "
            f"normal) leaves no room"
        )
    return moved, worst


def keep_clear(
    track: Track,
    corr: Corridor,
    resolve: Callable[[np.ndarray], np.ndarray],
    line: Any,
    build: Callable[[np.ndarray], Any],
    cfg: RacelineConfig,
) -> tuple[Any, dict[str, Any]]:
    """The corrective iteration: check the line densely, tighten, re-solve, until clear.

    Args:
        track: the track.
        corr: the corridor of the solver (its bounds are tightened in place).
        resolve: solves the QP again on the tightened corridor from the given offsets.
        line: the current :class:`~mjrace.raceline.line.Raceline` (offsets at ``corr.s``).
        build: offsets to a Raceline.
        cfg: the settings (``clearance_*``).

    Returns:
        ``(line, report)``: the final line and ``{"rounds": corrective solves,
        "min_clearance_m": smallest distance of the line's centre to a boundary}``.
    """
    if not (cfg.clearance_check_step_m > 0 and cfg.clearance_tolerance_m >= 0):
        raise RacelineError(
            f"clearance_check_step_m must be positive and clearance_tolerance_m >= 0, got "
            f"{cfg.clearance_check_step_m} and {cfg.clearance_tolerance_m}"
        )
    rounds = 0
    while True:
        clear = path_clearance(
            track, line.path, cfg.clearance_check_step_m, near=corr.width
        )
        short = 0.5 * corr.width - clear.min
        if short <= cfg.clearance_tolerance_m:
            break
        if rounds >= cfg.clearance_max_rounds:
            if cfg.clearance_max_rounds == 0:
                break
            i = int(np.argmin(np.minimum(clear.left, clear.right)))
            side = "left" if clear.left[i] < clear.right[i] else "right"
            raise RacelineError(
                f"after {rounds} corrective solves the racing line still comes to "
                f"{clear.min:.3f} m of the {side} boundary at s = {clear.s[i]:.1f} m (it should "
                f"keep {0.5 * corr.width:.3f} m; RacelineConfig.clearance_max_rounds)"
            )
        alpha = np.asarray(line.offset, dtype=float)
        tighten_corridor(corr, clear, alpha, cfg.clearance_tolerance_m)
        line = build(resolve(np.clip(alpha, corr.lb, corr.ub)))
        rounds += 1
    return line, {"rounds": rounds, "min_clearance_m": round(clear.min, 4)}
