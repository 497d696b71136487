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

On a track that crosses itself (a bridge, :mod:`mjrace.tracks.crossings`) the two branches lie
on top of each other in the plan: each sample is projected onto its own branch (the hint follows
the line) and measured against its own road's boundaries only (the other branch's boundary
points inside the crossing are left out).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from mjrace.errors import RacelineError
from mjrace.raceline.config import RacelineConfig
from mjrace.raceline.mincurv import Corridor
from mjrace.tracks.crossings import crossings_of, in_window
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
    left, right, _ = _boundary_samples(track, step)
    return left, right


def _boundary_samples(track: Track, step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = max(8, int(np.ceil(track.length / step)))
    s = np.union1d(np.linspace(0.0, track.length, n, endpoint=False), track.s_points)
    c, nrm = track.xy(s), track.normal(s)
    left = c + track.width_left(s)[:, None] * nrm
    right = c - track.width_right(s)[:, None] * nrm
    return left, right, s


def outside_window(s_poly: np.ndarray, window: tuple[float, float], length: float) -> np.ndarray:
    """Mask of the boundary points whose ``s`` lies outside ``window`` (the ones kept)."""
    return ~np.array([in_window(float(v), window, length) for v in s_poly], dtype=bool)


def line_branch_s(track: Track, pts: np.ndarray, crossings: list) -> np.ndarray:
    """Centerline ``s`` of the points of a closed line sampled in order, each projected near
    a hint that follows the line (a plain projection jumps to the other branch at a crossing).
    The hint is anchored at a sample far from every crossing and carried along the line by the
    projection's own steps, the jumps replaced by a typical step."""
    s0, e0 = track.to_frenet(pts)
    L = track.length
    ds = (np.roll(s0, -1) - s0 + 0.5 * L) % L - 0.5 * L
    typical = float(np.median(np.abs(ds)))
    ds = np.where(np.abs(ds) > 10.0 * max(typical, 1e-9), np.median(ds), ds)
    cum = np.concatenate([[0.0], np.cumsum(ds[:-1])])
    span = 2.0 * float(np.max(track.widths_at_points))
    far = [k for k in range(0, len(pts), max(1, len(pts) // 64))
           if not any(in_window(float(s0[k]), (c.window_a[0] - span, c.window_a[1] + span), L)
                      or in_window(float(s0[k]), (c.window_b[0] - span, c.window_b[1] + span), L)
                      for c in crossings)]  # fmt: skip
    k = far[0] if far else 0
    hint = (s0[k] + cum - cum[k]) % L
    s, _ = track.to_frenet(pts, s_hint=hint)
    return s


def _distance_to_polyline(
    points: np.ndarray, poly: np.ndarray, near: float, fallback: np.ndarray,
    keep: np.ndarray | None = None,
) -> np.ndarray:
    """Distance of each point to the closed polyline ``poly``.

    To the nearest segment for the points with a vertex closer than ``near`` plus the longest
    segment: their nearest point lies on a segment next to one of their
    :data:`NEAREST_VERTICES` nearest vertices (unless the polyline folds back on itself within
    that distance). The other points are farther than ``near`` from
    the polyline and get ``fallback`` (an upper bound: the gap along the centerline normal).

    ``keep``: mask of the vertices that count; a segment counts only when both its ends do (a
    crossing's other branch is left out as a gap in the polyline, not by moving its points far
    away: the segment from the last kept vertex to a far point is a long ray, and on Suzuka's
    crossing it passed 0.07 m from the line, which then found no room).
    """
    m = len(poly)
    keep = np.ones(m, dtype=bool) if keep is None else np.asarray(keep, dtype=bool)
    kept = np.flatnonzero(keep)
    out = np.array(fallback, dtype=float)
    if len(kept) == 0:
        return out
    tree = cKDTree(poly[kept])
    seg_len = np.linalg.norm(np.roll(poly, -1, axis=0) - poly, axis=1)
    valid = keep & np.roll(keep, -1)  # segments with both ends kept
    h = float(np.max(seg_len[valid])) if np.any(valid) else 0.0
    k = min(NEAREST_VERTICES, len(kept))
    d_vertex, idx = tree.query(points, k=k, distance_upper_bound=near + h)
    d_vertex = np.asarray(d_vertex).reshape(len(points), k)
    idx = np.asarray(idx).reshape(len(points), k)
    close = np.flatnonzero(np.isfinite(d_vertex[:, 0]))
    if len(close) == 0:
        return out
    q = points[close]
    # vertices beyond the bound come back as index len(kept): use the nearest one in their place
    idx = idx[close]
    idx = kept[np.where(idx < len(kept), idx, idx[:, :1])]
    starts = np.concatenate([idx, (idx - 1) % m], axis=1)
    ok = valid[starts]
    a = poly[starts]
    # a segment that does not count shrinks to its start (a kept vertex for the first half of
    # ``starts``; the second half's start may not count at all: then it is ignored)
    ab = np.where(ok[..., None], poly[(starts + 1) % m] - a, 0.0)
    ap = q[:, None, :] - a
    dot = np.einsum("pkd,pkd->pk", ap, ab) / np.maximum(np.einsum("pkd,pkd->pk", ab, ab), 1e-300)
    d = ap - np.clip(dot, 0.0, 1.0)[..., None] * ab
    d2 = np.where(ok | keep[starts], np.einsum("pkd,pkd->pk", d, d), np.inf)
    out[close] = np.sqrt(np.min(d2, axis=1))
    return out


def points_clearance(
    track: Track, xy: np.ndarray, step: float = 0.1, near: float = np.inf, ordered: bool = False
) -> Clearance:
    """Distances of the points ``xy`` (``(M, 2)``) to the boundaries of ``track``, whose
    polylines are sampled every ``step`` metres (and at the track's points). ``ordered``: the
    points are a closed line sampled in order (so that, where the track crosses itself, each
    is projected onto its own branch).

    Distances up to ``near`` are measured (Euclidean, to the nearest boundary segment); points
    farther from a boundary get their gap to it along the centerline normal, which is never
    shorter. The default measures every point.
    """
    pts = np.asarray(xy, dtype=float).reshape(-1, 2)
    left, right, s_poly = _boundary_samples(track, step)
    crossings = crossings_of(track)
    if crossings and ordered:
        s = line_branch_s(track, pts, crossings)
        s, e = track.to_frenet(pts, s_hint=s)
    else:
        s, e = track.to_frenet(pts)
    gap_l = track.width_left(s) - e
    gap_r = track.width_right(s) + e
    dl = _distance_to_polyline(pts, left, near, np.abs(gap_l))
    dr = _distance_to_polyline(pts, right, near, np.abs(gap_r))
    L = track.length
    for c in crossings:  # measured against their own branch's road only
        # around the crossing, out to where the other road is farther than ``near`` anyway
        reach = (near if np.isfinite(near) else 2.0 * float(np.max(track.widths_at_points))) / math.sin(
            math.radians(c.angle_deg))
        win_a = (c.window_a[0] - reach, c.window_a[1] + reach)
        win_b = (c.window_b[0] - reach, c.window_b[1] + reach)
        for mine, other in ((win_a, win_b), (win_b, win_a)):
            here = np.flatnonzero([in_window(float(v), mine, L) for v in s])
            if len(here):
                q = pts[here]
                keep = outside_window(s_poly, other, L)
                dl[here] = _distance_to_polyline(q, left, near, np.abs(gap_l[here]), keep)
                dr[here] = _distance_to_polyline(q, right, near, np.abs(gap_r[here]), keep)
    return Clearance(s, e, np.where(gap_l < 0, -dl, dl), np.where(gap_r < 0, -dr, dr))


def path_clearance(
    track: Track, path: Track, step: float = 0.1, near: float = np.inf
) -> Clearance:
    """:func:`points_clearance` of a closed line (a :class:`Track` through its points, e.g.
    ``Raceline.path``) sampled every ``step`` metres along its own arc length."""
    return points_clearance(track, path.xy(path.sample(step)), step, near, ordered=True)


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
