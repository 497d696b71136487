"""Geometric validity checks of a :class:`~mjrace.tracks.track.Track`.

A track is valid when

* its smallest centerline radius is at least ``min_radius`` (when one is asked for);
* neither boundary folds: on the inner side of a turn the offset curve ``c(s) + e n(s)`` has
  curvature ``kappa / (1 - kappa e)``, which blows up (the boundary forms a cusp and reverses)
  when ``|kappa| * w_inner >= 1``;
* neither boundary crosses itself and the left and right boundaries do not cross each other
  (which catches figure-eights and parts of the track lying on top of each other), except where
  the centerline crosses itself cleanly with the two roads separated in height (a bridge:
  :mod:`mjrace.tracks.crossings`).

Every failure raises :class:`~mjrace.errors.TrackError` naming the problem and the place along
the centerline (``s`` in metres).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely

from mjrace.errors import TrackError
from mjrace.tracks.crossings import Crossing, CrossingConfig, in_window, separated_crossings
from mjrace.tracks.track import Track


@dataclass(frozen=True)
class ValidationConfig:
    """Resolution and tolerances of :func:`validate_track`.

    Attributes:
        step_m: spacing in ``s`` of the samples used for curvature and boundary checks (metres).
            A track shorter than ``max_samples * step_m`` uses this spacing.
        max_samples: cap on the samples per boundary; long real tracks use a coarser step so
            that validation stays fast (a 6 km track at 0.5 m would give 12k segments).
        fold_margin: the inner boundary folds when ``|kappa| * w_inner >= fold_margin``
            (1.0 is the exact cusp condition).
        crossing: what makes a crossing of the centerline acceptable (a clean X, the roads
            separated in height).
    """

    step_m: float = 0.5
    max_samples: int = 20000
    fold_margin: float = 1.0
    crossing: CrossingConfig = field(default_factory=CrossingConfig)


def _where(track: Track, s: float) -> str:
    return f"at s={s:.1f} m"


def _segments(poly: np.ndarray) -> np.ndarray:
    """Closed polyline ``(M, 2)`` to shapely segments (M of them, the last one closing)."""
    a = poly
    b = np.roll(poly, -1, axis=0)
    return shapely.linestrings(np.stack([a, b], axis=1))


def _crossing_pairs(seg_a, seg_b, same: bool, n: int) -> np.ndarray:
    """Index pairs ``(i, j)`` of intersecting segments; for ``same`` skip neighbours."""
    tree = shapely.STRtree(seg_b)
    pairs = tree.query(seg_a, predicate="intersects")
    i, j = pairs
    if same:
        d = np.abs(i - j)
        d = np.minimum(d, n - d)
        keep = d > 1
        i, j = i[keep], j[keep]
    return np.stack([i, j], axis=0)


def validate_track(
    track: Track, min_radius: float | None = None, config: ValidationConfig | None = None
) -> None:
    """Raise :class:`TrackError` if ``track`` is not a drivable closed track.

    Args:
        track: the track to check.
        min_radius: if given, the smallest allowed radius of the centerline in metres.
        config: sampling resolution and tolerances.

    Raises:
        TrackError: naming the track, the problem and the place along ``s``.
    """
    cfg = config or ValidationConfig()
    step = max(cfg.step_m, track.length / cfg.max_samples)
    s = track.sample(step)
    kappa = track.curvature(s)
    name = track.name
    if min_radius is not None:
        kmax = float(np.max(np.abs(kappa)))
        if kmax > 0 and 1.0 / kmax < min_radius:
            i = int(np.argmax(np.abs(kappa)))
            raise TrackError(
                f"track {name!r}: radius {1.0 / kmax:.2f} m {_where(track, s[i])} is below the "
                f"minimum {min_radius:g} m"
            )
    wl = track.width_left(s)
    wr = track.width_right(s)
    w_inner = np.where(kappa > 0, wl, wr)
    fold = np.abs(kappa) * w_inner
    if np.any(fold >= cfg.fold_margin):
        i = int(np.argmax(fold))
        side = "left" if kappa[i] > 0 else "right"
        raise TrackError(
            f"track {name!r}: the {side} boundary folds {_where(track, s[i])} "
            f"(radius {1.0 / abs(kappa[i]):.2f} m is smaller than the {side} width "
            f"{w_inner[i]:.2f} m)"
        )
    left, right = track.boundaries(step)
    n = len(s)
    seg_l, seg_r = _segments(left), _segments(right)
    bridged = _BridgedPairs(track, cfg.crossing)
    for label, seg in (("left", seg_l), ("right", seg_r)):
        ij = bridged.drop(_crossing_pairs(seg, seg, True, n), s)
        if ij.shape[1]:
            a, b = sorted((float(s[ij[0, 0]]), float(s[ij[1, 0]])))
            raise TrackError(
                f"track {name!r}: the {label} boundary intersects itself between "
                f"s={a:.1f} m and s={b:.1f} m"
            )
    ij = bridged.drop(_crossing_pairs(seg_l, seg_r, False, n), s)
    if ij.shape[1]:
        raise TrackError(
            f"track {name!r}: the left boundary at s={float(s[ij[0, 0]]):.1f} m crosses the "
            f"right boundary at s={float(s[ij[1, 0]]):.1f} m"
        )


class _BridgedPairs:
    """Drops the boundary intersections that lie where a grade-separated crossing puts one
    road over the other (found only once a boundary intersection asks for it)."""

    def __init__(self, track: Track, config: CrossingConfig) -> None:
        self.track, self.config = track, config
        self.crossings: list[Crossing] | None = None

    def drop(self, ij: np.ndarray, s: np.ndarray) -> np.ndarray:
        if not ij.shape[1]:
            return ij
        if self.crossings is None:
            # raises for a crossing without the clearance, naming it
            self.crossings = separated_crossings(self.track, self.config)
        crossings = self.crossings
        L = self.track.length

        def explained(a: float, b: float) -> bool:
            return any((in_window(a, c.window_a, L) and in_window(b, c.window_b, L))
                       or (in_window(b, c.window_a, L) and in_window(a, c.window_b, L))
                       for c in crossings)  # fmt: skip

        keep = [k for k in range(ij.shape[1]) if not explained(float(s[ij[0, k]]), float(s[ij[1, k]]))]
        return ij[:, keep]


def is_valid(track: Track, min_radius: float | None = None) -> bool:
    """``True`` when :func:`validate_track` passes."""
    try:
        validate_track(track, min_radius)
    except TrackError:
        return False
    return True
