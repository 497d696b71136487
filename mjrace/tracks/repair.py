"""Repairs of imported centerlines that would otherwise be refused: inner widths that fold.

Real centerlines (the TUM racetrack database among them) carry small kinks: a few metres where
the interpolated centerline's radius dips well below the corner's (Spa's La Source: 24 m, then
6.7 m, then 13 m within 6 m). On the inner side of such a kink the boundary ``c(s) + e n(s)``
folds into a cusp when ``|kappa| * w_inner >= 1`` (:mod:`mjrace.tracks.validate`), and the walls
built on it would cross themselves. :func:`narrow_folding_widths` narrows the inner width at the
input points around each kink until ``|kappa| * w_inner <= target`` everywhere, and reports
each change. Tracks without folds come back unchanged (the same object).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mjrace.tracks.track import Track


@dataclass(frozen=True)
class FoldRepairConfig:
    """How folding inner widths are narrowed.

    Attributes:
        trigger: repair where ``|kappa| * w_inner`` reaches this (1.0 is the cusp).
        target: narrow the inner width to ``target / |kappa|`` there (below the cusp, so the
            boundary's own radius ``(1 - |kappa| w) / |kappa|`` stays positive).
        step_m: spacing of the curvature samples checked between input points.
        max_rounds: narrowing rounds (a narrowed point changes the interpolated width on both
            of its segments; two rounds are usually enough).
    """

    trigger: float = 0.98
    target: float = 0.9
    step_m: float = 0.25
    max_rounds: int = 6


@dataclass(frozen=True)
class WidthRepair:
    """One narrowed width at an input point."""

    s_m: float
    side: str
    width_before_m: float
    width_after_m: float

    def describe(self) -> str:
        return (f"{self.side} width narrowed at s={self.s_m:.1f} m from {self.width_before_m:.2f} m "
                f"to {self.width_after_m:.2f} m (the boundary would fold)")


def narrow_folding_widths(track: Track, config: FoldRepairConfig | None = None) -> tuple[Track, list[WidthRepair]]:
    """``track`` with its inner widths narrowed where they fold, and the list of changes."""
    cfg = config or FoldRepairConfig()
    wr, wl = track.widths_at_points
    wr0, wl0 = wr.copy(), wl.copy()
    sp = track.s_points
    n = len(sp)
    s = track.sample(cfg.step_m)
    kappa = track.curvature(s)
    # the input points whose widths interpolate each sample: the segment's two ends
    seg = np.clip(np.searchsorted(sp, s, side="right") - 1, 0, n - 1)
    ends = (seg, (seg + 1) % n)
    changed = False
    cur = track  # the widths as read; rebuilt only once some are narrowed
    for _ in range(cfg.max_rounds):
        if changed:
            cur = Track(track.points, wr, wl, name=track.name, sampling=track.sampling)
        w_inner = np.where(kappa > 0, cur.width_left(s), cur.width_right(s))
        bad = np.abs(kappa) * w_inner >= cfg.trigger
        if not bad.any():
            break
        changed = True
        need = cfg.target / np.abs(kappa[bad])
        left = kappa[bad] > 0
        for end in ends:
            idx = end[bad]
            np.minimum.at(wl, idx[left], need[left])
            np.minimum.at(wr, idx[~left], need[~left])
    if not changed:
        return track, []
    repairs = [
        WidthRepair(float(sp[i]), side, float(before[i]), float(after[i]))
        for side, before, after in (("left", wl0, wl), ("right", wr0, wr))
        for i in np.flatnonzero(after < before)
    ]
    z = track.elevation(sp) if not track.is_flat else None
    bank = track.banking(sp) if not track.is_flat else None
    return Track(track.points, wr, wl, z=z, bank=bank, name=track.name, sampling=track.sampling), repairs
