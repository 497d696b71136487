"""The lane-change rule of a race: no lane change on a straight while a rival is near.

The paper (after Thakkar et al.) counts *illegal lane changes*: a car that changes lanes between
two consecutive checkpoints on a straight, while another car is within ``range_m`` along the
track (the rule is about blocking; alone, a car changes lanes freely). Lanes split the track's
width at each checkpoint into ``n_lanes`` equal parts (lane 0 on the right). A checkpoint is on a
straight when the centerline's |curvature| stays below ``straight_kappa`` over the segment that
leads to the next checkpoint. :class:`~mjrace.sim.race.Race` owns one and counts into each car's
record, so every interface (environments, PettingZoo, training, races) sees the count.
"""

from __future__ import annotations

import math

import numpy as np

from mjrace.tracks import Track


class LaneChangeRule:
    """Counts each car's lane changes between consecutive checkpoints that lie on straights.

    Args:
        track: the track.
        checkpoint_s: ``(K,)`` arc length of the race's checkpoints.
        n_cars: cars in the race.
        n_lanes: lanes per checkpoint cross-section.
        straight_kappa: |curvature| (1/m) below which a segment is straight.
        range_m: a lane change is illegal only while another car is within this distance
            along the track.
    """

    def __init__(self, track: Track, checkpoint_s: np.ndarray, n_cars: int, n_lanes: int,
                 straight_kappa: float, range_m: float) -> None:
        self.params = (n_lanes, straight_kappa, range_m)
        self.wl = track.width_left(checkpoint_s)
        self.wr = track.width_right(checkpoint_s)
        self.n_lanes = n_lanes
        self.range_m = range_m
        s_dense = track.sample(0.5)
        kappa = np.abs(track.curvature(s_dense))
        # A checkpoint is on a straight when the segment after the previous one (the one a car
        # just drove, from checkpoint k - 1 to k) is straight: max_k[j] is segment j -> j + 1's.
        seg = np.searchsorted(checkpoint_s, s_dense, side="right") - 1
        max_k = np.zeros(len(checkpoint_s))
        np.maximum.at(max_k, seg, kappa)
        self.straight = np.roll(max_k, 1) < straight_kappa
        self.last_lane: list[int | None] = [None] * n_cars
        self.count = np.zeros(n_cars, dtype=int)

    def reset(self) -> None:
        self.last_lane = [None] * len(self.last_lane)
        self.count[:] = 0

    def lane(self, k: int, e: float) -> int:
        """Lane index (0 = rightmost) of lateral offset ``e`` at checkpoint ``k``."""
        frac = (e + self.wr[k]) / (self.wl[k] + self.wr[k])
        return int(np.clip(math.floor(frac * self.n_lanes), 0, self.n_lanes - 1))

    def update(self, i: int, checkpoint_index: int, e: float, rival_near: bool = True) -> bool:
        """Car ``i`` passed checkpoint ``checkpoint_index`` (unwrapped) at offset ``e``; returns
        whether that was an illegal lane change (and counts it)."""
        k = checkpoint_index % len(self.straight)
        lane = self.lane(k, e)
        prev = self.last_lane[i]
        illegal = prev is not None and lane != prev and bool(self.straight[k]) and rival_near
        if illegal:
            self.count[i] += 1
        self.last_lane[i] = lane
        return illegal
