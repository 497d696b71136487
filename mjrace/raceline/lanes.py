"""The lane grid of the high-level planner: checkpoints x lanes, and the racing line's lane.

At each checkpoint ``s_k`` (centerline arc length) the usable cross-section
``[-w_right + margin, w_left - margin]`` is split into ``L`` equal lanes. Lane ``0`` is the
right-most (most negative e), lane ``L-1`` the left-most: indices increase with ``e`` (e > 0 is
left, as everywhere in mjrace). The *optimal lane* at a checkpoint is the lane containing the
point where the racing line crosses the checkpoint's normal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mjrace.errors import RacelineError
from mjrace.tracks.track import Track


@dataclass(frozen=True)
class LaneGridConfig:
    """Settings of :func:`make_lane_grid`.

    Attributes:
        straight_kappa: a segment between two checkpoints is a straight when the centerline's
            ``|kappa|`` stays below this everywhere on it (1/m).
        straight_sample_m: spacing at which the curvature is checked over a segment (m).
    """

    straight_kappa: float = 0.01
    straight_sample_m: float = 0.5


@dataclass
class LaneGrid:
    """Checkpoints and lanes.

    Attributes:
        checkpoint_s: ``(K,)`` centerline arc lengths of the checkpoints (m).
        lane_offsets: ``(K, L)`` lateral offsets e of the lane centres (m, > 0 left).
        lane_edges: ``(K, L+1)`` offsets of the lane edges, increasing.
        lane_xy: ``(K, L, 2)`` world positions of the lane centres.
        optimal_lane: ``(K,)`` index of the lane the racing line crosses.
        raceline_offset: ``(K,)`` offset of the racing line at each checkpoint (m).
        raceline_speed: ``(K,)`` racing-line speed where it crosses each checkpoint (m/s).
        is_straight: ``(K,)`` whether the segment from checkpoint k to k+1 is a straight.
        track_length: centerline length (m), for periodic look-ups.
    """

    checkpoint_s: np.ndarray
    lane_offsets: np.ndarray
    lane_edges: np.ndarray
    lane_xy: np.ndarray
    optimal_lane: np.ndarray
    raceline_offset: np.ndarray
    raceline_speed: np.ndarray
    is_straight: np.ndarray
    track_length: float

    @property
    def n_checkpoints(self) -> int:
        return len(self.checkpoint_s)

    @property
    def n_lanes(self) -> int:
        return self.lane_offsets.shape[1]

    def checkpoint_index(self, s: np.ndarray | float) -> np.ndarray:
        """Index of the last checkpoint at or before centerline ``s`` (periodic)."""
        ss = np.mod(s, self.track_length)
        return np.searchsorted(self.checkpoint_s, ss, side="right") - 1

    def lane_of(self, s: np.ndarray | float, e: np.ndarray | float) -> np.ndarray:
        """Lane index of the Frenet point ``(s, e)``, with the lane edges interpolated linearly
        in ``s`` between checkpoints; points outside the usable width go to the outer lanes."""
        ss = np.mod(np.asarray(s, dtype=float), self.track_length)
        e = np.asarray(e, dtype=float)
        sp = np.append(self.checkpoint_s, self.checkpoint_s[0] + self.track_length)
        edges = np.vstack([self.lane_edges, self.lane_edges[:1]])
        s_adj = np.where(ss < self.checkpoint_s[0], ss + self.track_length, ss)
        inner = np.stack(
            [np.interp(s_adj, sp, edges[:, j]) for j in range(1, self.n_lanes)], axis=-1
        )
        return np.sum(e[..., None] >= inner, axis=-1)


def make_lane_grid(
    track: Track,
    raceline,
    n_checkpoints: int | None = None,
    n_lanes: int = 5,
    margin: float = 0.0,
    spacing: float | None = None,
    config: LaneGridConfig | None = None,
) -> LaneGrid:
    """Build the lane grid of ``track`` for the planner.

    Args:
        track: the track (centerline and widths).
        raceline: its :class:`~mjrace.raceline.line.Raceline`.
        n_checkpoints: number of equally spaced checkpoints (first at ``s = 0``); or give
            ``spacing`` instead.
        n_lanes: lanes per checkpoint.
        margin: distance kept from each boundary (m), e.g. half the car's width.
        spacing: checkpoint spacing along the centerline (m), rounded to fit the loop.
        config: thresholds.

    Raises:
        RacelineError: bad counts, or a checkpoint where the margins leave no room.
    """
    cfg = config or LaneGridConfig()
    if (n_checkpoints is None) == (spacing is None):
        raise RacelineError("give exactly one of n_checkpoints and spacing")
    if spacing is not None:
        if not spacing > 0:
            raise RacelineError(f"checkpoint spacing must be positive, got {spacing}")
        n_checkpoints = max(2, int(round(track.length / spacing)))
    assert n_checkpoints is not None
    if n_checkpoints < 2 or n_lanes < 1:
        raise RacelineError(f"need >= 2 checkpoints and >= 1 lane, got {n_checkpoints}, {n_lanes}")
    s_k = np.linspace(0.0, track.length, int(n_checkpoints), endpoint=False)
    lo = -track.width_right(s_k) + margin
    hi = track.width_left(s_k) - margin
    if np.any(hi <= lo):
        i = int(np.argmin(hi - lo))
        raise RacelineError(
            f"lane margin {margin:g} m leaves no room at checkpoint {i} (s = {s_k[i]:.1f} m)"
        )
    frac = np.linspace(0.0, 1.0, n_lanes + 1)
    edges = lo[:, None] + (hi - lo)[:, None] * frac[None, :]
    centres = 0.5 * (edges[:, 1:] + edges[:, :-1])
    xy = track.xy(s_k)[:, None, :] + centres[..., None] * track.normal(s_k)[:, None, :]
    e_line = raceline.offset_at(s_k)
    lane = np.clip(np.sum(e_line[:, None] >= edges[:, 1:-1], axis=1), 0, n_lanes - 1)
    # Speed where the line crosses the checkpoint: project that point onto the line's path.
    cross = track.to_cartesian(s_k, e_line)
    s_line, _ = raceline.path.to_frenet(cross)
    v = raceline.speed(s_line)
    straight = np.empty(len(s_k), dtype=bool)
    s_next = np.append(s_k[1:], track.length)
    for k in range(len(s_k)):
        n = max(2, int(np.ceil((s_next[k] - s_k[k]) / cfg.straight_sample_m)) + 1)
        ss = np.linspace(s_k[k], s_next[k], n)
        straight[k] = bool(np.max(np.abs(track.curvature(ss))) < cfg.straight_kappa)
    return LaneGrid(s_k, centres, edges, xy, lane.astype(int), e_line, v, straight,
                    float(track.length))
