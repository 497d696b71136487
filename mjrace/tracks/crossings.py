"""Where a centerline crosses itself, and the bridge that makes such a track drivable.

A circuit such as Suzuka passes over itself: its centerline, seen from above, crosses itself
once, and the two branches are separated in height by a bridge. mjrace takes a crossing as
valid when it is a clean X and the two road surfaces are at least
:attr:`CrossingConfig.clearance_m` apart in height over the whole stretch where the roads overlap
(:func:`find_crossings` reports each one: the arc length of both branches, their angle and
their vertical separation). A TUM file has no height, so a flat file with crossings gets a
bridge on import (:func:`add_bridges`): one branch ramps up over the other and down again, with
raised-cosine ramps whose steepest slope is :attr:`CrossingConfig.max_grade`.

A crossing that is not a clean X (branches that meet at a shallow angle, or roads that overlap
along their length) is refused with a message naming where.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from mjrace.errors import TrackError
from mjrace.tracks.track import Track

#: Heights within this of the clearance count as clear (the elevation spline between its points
#: may sag by a fraction of a millimetre where a bridge's plateau meets its ramps).
HEIGHT_TOLERANCE_M = 1e-3


@dataclass(frozen=True)
class CrossingConfig:
    """What makes a crossing acceptable, and the bridge built over one.

    Attributes:
        min_angle_deg: the two branches must cross at this angle or more (a clean X).
        clearance_m: vertical distance between the two road surfaces over the stretch where
            the roads overlap: the car's height, a margin and the deck (4.5 m for a full-size
            car; scale it with the track for a small one).
        max_grade: steepest slope of a bridge's ramps (rise over run).
        margin_m: the overlap stretch of each branch is lengthened by this much at both ends
            (the walls' thickness and room for the deck's edge).
        step_m: spacing of the centerline samples the crossings are found on.
    """

    min_angle_deg: float = 20.0
    clearance_m: float = 4.5
    max_grade: float = 0.06
    margin_m: float = 2.0
    step_m: float = 0.5

    def __post_init__(self) -> None:
        if not (0.0 < self.min_angle_deg <= 90.0):
            raise TrackError(f"CrossingConfig.min_angle_deg must be in (0, 90], got {self.min_angle_deg}")
        for name in ("clearance_m", "max_grade", "step_m"):
            if not getattr(self, name) > 0:
                raise TrackError(f"CrossingConfig.{name} must be > 0, got {getattr(self, name)}")
        if not self.margin_m >= 0:
            raise TrackError(f"CrossingConfig.margin_m must be >= 0, got {self.margin_m}")


@dataclass(frozen=True)
class Crossing:
    """One place where the centerline passes over (or under) itself.

    Attributes:
        s_a, s_b: arc length of the crossing point on the first and the second branch
            (``s_a < s_b``).
        angle_deg: angle between the two branches' directions there (0-90).
        window_a, window_b: the stretch ``(start, end)`` of each branch over which its road
            overlaps the other branch's (plus the margin).
        separation_m: the smallest vertical distance between the two road centres over the
            windows (signed: positive when branch b is above).
    """

    s_a: float
    s_b: float
    angle_deg: float
    window_a: tuple[float, float]
    window_b: tuple[float, float]
    separation_m: float

    def as_dict(self) -> dict:
        return {"s_a_m": round(self.s_a, 2), "s_b_m": round(self.s_b, 2),
                "angle_deg": round(self.angle_deg, 1), "separation_m": round(self.separation_m, 3),
                "window_a_m": [round(v, 2) for v in self.window_a],
                "window_b_m": [round(v, 2) for v in self.window_b]}  # fmt: skip


def _half_window(track: Track, s_self: float, s_other: float, angle: float, margin: float) -> float:
    """Half the length of the stretch of one branch whose road overlaps the other's."""
    wl_o, wr_o = track.widths_at(s_other)
    wl_s, wr_s = track.widths_at(s_self)
    sin_a, tan_a = math.sin(angle), math.tan(angle)
    return max(wl_o, wr_o) / sin_a + max(wl_s, wr_s) / tan_a + margin


def find_crossings(track: Track, config: CrossingConfig | None = None) -> list[Crossing]:
    """Every place where the centerline crosses itself, as :class:`Crossing` s.

    Raises:
        TrackError: a crossing that is not a clean X (shallower than ``min_angle_deg``).
    """
    cfg = config or CrossingConfig()
    step = max(cfg.step_m, track.length / 20000)
    s = track.sample(step)
    xy = track.to_cartesian(s, np.zeros_like(s))
    n = len(s)
    seg = shapely.linestrings(np.stack([xy, np.roll(xy, -1, axis=0)], axis=1))
    i, j = shapely.STRtree(seg).query(seg, predicate="intersects")
    d = np.abs(i - j)
    keep = (np.minimum(d, n - d) > 2) & (i < j)
    found: list[Crossing] = []
    for a, b in zip(i[keep].tolist(), j[keep].tolist()):
        if any(c.window_a[0] - step <= s[a] <= c.window_a[1] + step
               and c.window_b[0] - step <= s[b] <= c.window_b[1] + step for c in found):  # fmt: skip
            continue  # the same crossing, found on a neighbouring segment
        p = shapely.intersection(seg[a], seg[b])
        px, py = (shapely.get_coordinates(p)[0] if not shapely.is_empty(p) else xy[a])
        s_a, _ = track.project_near(float(px), float(py), float(s[a]))
        s_b, _ = track.project_near(float(px), float(py), float(s[b]))
        ta = track.heading_curvature_at(s_a)[0]
        tb = track.heading_curvature_at(s_b)[0]
        diff = abs((ta - tb + math.pi) % (2 * math.pi) - math.pi)
        angle = min(diff, math.pi - diff)
        if math.degrees(angle) < cfg.min_angle_deg:
            raise TrackError(
                f"track {track.name!r}: the centerline at s={s_a:.1f} m and s={s_b:.1f} m meets "
                f"itself at {math.degrees(angle):.1f} degrees, not a clean crossing (at least "
                f"{cfg.min_angle_deg:g} degrees): the branches overlap along their length"
            )
        ha = _half_window(track, s_a, s_b, angle, cfg.margin_m)
        hb = _half_window(track, s_b, s_a, angle, cfg.margin_m)
        win_a, win_b = (s_a - ha, s_a + ha), (s_b - hb, s_b + hb)
        found.append(Crossing(s_a, s_b, math.degrees(angle), win_a, win_b, _separation(track, win_a, win_b)))
    return sorted(found, key=lambda c: c.s_a)


def crossings_of(track: Track) -> list[Crossing]:
    """:func:`find_crossings` with the default settings, computed once per track object (a
    Track does not change after it is built)."""
    cached = getattr(track, "_crossings_default", None)
    if cached is None:
        cached = find_crossings(track)
        track._crossings_default = cached  # type: ignore[attr-defined]
    return cached


def _separation(track: Track, win_a: tuple[float, float], win_b: tuple[float, float]) -> float:
    """Smallest height of branch b over branch a across their overlap windows (signed)."""
    za = track.elevation(np.linspace(*win_a, 25))
    zb = track.elevation(np.linspace(*win_b, 25))
    if np.min(zb) - np.max(za) >= np.min(za) - np.max(zb):
        return float(np.min(zb) - np.max(za))
    return -float(np.min(za) - np.max(zb))


def in_window(s: float, window: tuple[float, float], length: float) -> bool:
    """Whether arc length ``s`` lies in ``window`` (which may wrap past the start line)."""
    lo, hi = window
    return any(lo <= s + k * length <= hi for k in (-1, 0, 1))


def add_bridges(track: Track, config: CrossingConfig | None = None) -> tuple[Track, list[str]]:
    """``track`` with a bridge over every crossing that is not separated by ``clearance_m``,
    and a note per bridge (for ``import_notes``).

    Branch b (the later one along ``s``) is raised by the clearance over its overlap window,
    with raised-cosine ramps on both sides whose steepest slope is ``max_grade`` (the ramp
    length is ``pi h / (2 max_grade)``).

    Raises:
        TrackError: no room for the ramps (they would reach another crossing or the rest of
            the lap), naming the crossing.
    """
    cfg = config or CrossingConfig()
    crossings = [c for c in find_crossings(track, cfg) if abs(c.separation_m) < cfg.clearance_m - HEIGHT_TOLERANCE_M]
    if not crossings:
        return track, []
    L = track.length
    s_pts = track.s_points
    z = track.elevation(s_pts).astype(float).copy()
    notes = []
    for c in crossings:
        h = cfg.clearance_m - max(c.separation_m, 0.0)
        ramp = math.pi * h / (2.0 * cfg.max_grade)
        lo, hi = c.window_b[0] - ramp, c.window_b[1] + ramp
        span = hi - lo
        others = [o for o in crossings if o is not c]
        if span >= L or in_window(c.s_a, (lo, hi), L) or any(
            in_window(o.s_a, (lo, hi), L) or in_window(o.s_b, (lo, hi), L) for o in others
        ):
            raise TrackError(
                f"track {track.name!r}: no room for a bridge over the crossing at s={c.s_a:.1f} m "
                f"/ s={c.s_b:.1f} m: its ramps ({ramp:.0f} m each at {100 * cfg.max_grade:g} %) "
                f"would reach the other branch"
            )
        # distance of every point from the window, along s (wrapping)
        rel = (s_pts - c.window_b[0]) % L
        wlen = c.window_b[1] - c.window_b[0]
        bump = np.zeros_like(s_pts)
        bump[rel <= wlen] = h
        up = (rel > L - ramp)  # before the window
        t = (L - rel[up]) / ramp  # 1 at the ramp's foot, 0 at the window
        bump[up] = h * 0.5 * (1.0 + np.cos(math.pi * t))
        down = (rel > wlen) & (rel <= wlen + ramp)
        t = (rel[down] - wlen) / ramp
        bump[down] = h * 0.5 * (1.0 + np.cos(math.pi * t))
        z += bump
        notes.append(f"bridge: the branch at s={c.s_b:.1f} m raised {h:.2f} m over the one at "
                     f"s={c.s_a:.1f} m (crossing at {c.angle_deg:.0f} degrees), ramps of {ramp:.0f} m "
                     f"at most {100 * cfg.max_grade:g} %")  # fmt: skip
    bank = track.banking(s_pts) if track.has_banking else None
    wr, wl = track.widths_at_points
    out = Track(track.points, wr, wl, z=z, bank=bank, name=track.name, sampling=track.sampling)
    out.import_notes = list(track.import_notes) + notes
    return out, notes


def separated_crossings(track: Track, config: CrossingConfig | None = None) -> list[Crossing]:
    """The crossings of ``track``; raises :class:`TrackError` for one whose roads are closer
    in height than ``clearance_m`` (naming both branches and what a bridge needs)."""
    cfg = config or CrossingConfig()
    crossings = find_crossings(track, cfg)
    for c in crossings:
        if abs(c.separation_m) < cfg.clearance_m - HEIGHT_TOLERANCE_M:
            raise TrackError(
                f"track {track.name!r}: the centerline crosses itself at s={c.s_a:.1f} m and "
                f"s={c.s_b:.1f} m with {abs(c.separation_m):.2f} m of vertical separation (a "
                f"bridge needs {cfg.clearance_m:g} m; reading the file builds one unless bridges "
                f"are switched off)"
            )
    return crossings
