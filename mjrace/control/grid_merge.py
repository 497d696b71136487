"""From the start grid onto the racing line: the path a tracker follows until it is on the line.

A car on the grid stands metres to the side of the racing line (1.5 m from the centerline for
``h2h``, the line up to 3 m beyond on the other side). A tracker that steers for the line at
once turns to full lock from a standstill, reaches the line at 70 degrees and overshoots it into
the wall beyond (``lqr`` on 7 of 50 generated tracks, always from the grid's left slot, about
1 s after the start). :class:`GridMerge` instead gives the tracker, at its first step, a path
from where the car is onto the line: the racing line moved sideways by the car's offset,
blended back onto it with a smoothstep (:func:`~mjrace.control.offset_path.merge_path`) no
steeper than ``slope`` and bending no tighter than a few turning radii, with its own speed
profile on the blend.

With a rival alongside on the side the merge moves to, the car holds its lane instead (a
centerline offset for the tracker's lane mode) and merges from where it is once the rival is
clear: both cars merging onto the same line from a side-by-side grid drove into each other in
the first second. Once the car is past the blend, or a planner asks for a lane or a path, the
merge is over.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mjrace.control.offset_path import OffsetPath, OffsetPathConfig, merge_length, merge_path
from mjrace.errors import ConfigError


@dataclass(frozen=True)
class GridMergeConfig:
    """The path from the grid onto the racing line.

    Attributes:
        enabled: follow the merge path from the first step (``False``: steer for the line at
            once).
        slope: the merge path's steepest lateral slope, metres sideways per metre.
        radius_turning_radii: the merge path bends no tighter than this many of the car's
            smallest turning radius ``(l_f + l_r) / tan(delta_max)``.
        min_offset_m: a car closer than this to the racing line takes it directly.
        max_track_fraction: the blend is at most this fraction of the lap long.
        lateral_accel_fraction: a merge that starts at speed (after a hold) bends with at most
            this fraction of the car's grip ``(D_f + D_r) / m`` as sideways acceleration.
        max_hold_lengths: a car holds its lane beside a rival for at most this many car lengths
            travelled, then merges anyway (the rival's own rules keep them apart).
        alongside_lengths: a rival whose centre is within this many car lengths ahead of or
            behind the car's centre (along the car's heading) is alongside.
        clear_widths: a rival alongside blocks the merge when it is on the side the merge
            moves to, within the lateral distance still to go plus this many car widths.
        rejoin_from_speed: the speed profile of a rejoin path (:meth:`GridMerge.rejoin`)
            starts at the car's speed where the car is (``False``: periodic passes, which let
            the bend of the lead-in's step back to the line, just behind the car, cap the speed
            at the car: a car let go at 15.7 m/s found 11.4 there, braked at full force in the
            bend and spun).
        rejoin_length_factors: a rejoin path is built at these multiples of the shortest merge
            length (:func:`~mjrace.control.offset_path.merge_length`), and the one with the
            fastest profile over the longest of them is driven: a car let go along its held
            lane where the racing line crosses the track points up to 17 degrees off the line,
            and the shortest blend for its offset alone bent at 0.11 1/m (12.9 m/s for a car at
            15.9: it braked at full force in the bend and spun). ``(1.0,)``: the shortest only.
        rejoin_speed_tolerance_mps: of the rejoin paths whose slowest speed is within this of
            the fastest one's, the shortest is driven.
        path: grid, grip fractions and margins of the merge path.
    """

    enabled: bool = True
    slope: float = 0.25
    radius_turning_radii: float = 4.0
    min_offset_m: float = 0.05
    max_track_fraction: float = 0.25
    lateral_accel_fraction: float = 0.25
    max_hold_lengths: float = 30.0
    alongside_lengths: float = 1.5
    clear_widths: float = 1.5
    rejoin_from_speed: bool = True
    rejoin_length_factors: tuple[float, ...] = (1.0, 1.5, 2.25, 3.4, 5.0)
    rejoin_speed_tolerance_mps: float = 0.25
    path: OffsetPathConfig = field(default_factory=OffsetPathConfig)

    def __post_init__(self) -> None:
        for name in ("slope", "radius_turning_radii", "lateral_accel_fraction"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"GridMergeConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("alongside_lengths", "clear_widths", "min_offset_m", "max_hold_lengths"):
            if getattr(self, name) < 0:
                raise ConfigError(f"GridMergeConfig.{name} must be >= 0, got {getattr(self, name)}")
        if not self.rejoin_length_factors or min(self.rejoin_length_factors) <= 0:
            raise ConfigError(f"GridMergeConfig.rejoin_length_factors must be positive numbers, got {self.rejoin_length_factors}")
        if self.rejoin_speed_tolerance_mps < 0:
            raise ConfigError(f"GridMergeConfig.rejoin_speed_tolerance_mps must be >= 0, got {self.rejoin_speed_tolerance_mps}")
        if not 0 < self.max_track_fraction < 0.5:
            raise ConfigError(f"GridMergeConfig.max_track_fraction must be in (0, 0.5), got {self.max_track_fraction}")


def blocks_merge(car, states, index: int, d_now: float, config: GridMergeConfig) -> bool:
    """A rival alongside car ``index`` (``states``: every car's ``x, y, yaw, ...``) on the side
    that a move of ``-d_now`` metres (onto the racing line) goes to, within
    ``alongside_lengths`` car lengths ahead or behind, that is in the way (within the lateral
    distance still to go plus ``clear_widths`` car widths) or has the right of way: it is
    nearer the racing line (and will take it). Of two cars side by side on the grid, the one
    nearer the line merges and the other holds its lane."""
    x, y, yaw = (float(v) for v in states[index][:3])
    cs, sn = math.cos(yaw), math.sin(yaw)
    reach = config.alongside_lengths * float(car.length)
    lateral = abs(d_now) + config.clear_widths * float(car.width)
    for j, other in enumerate(states):
        if j == index:
            continue
        dx, dy = float(other[0]) - x, float(other[1]) - y
        ahead, side = cs * dx + sn * dy, -sn * dx + cs * dy
        if abs(ahead) < reach and side * d_now < 0 and (
                abs(side) < lateral or abs(d_now + side) < abs(d_now)):
            return True
    return False


class GridMerge:
    """The grid merge of one tracker (see the module docstring); one per agent and race."""

    def __init__(self, config: GridMergeConfig) -> None:
        self.config = config
        self.path: OffsetPath | None = None
        self.hold: float | None = None
        self._pending = config.enabled
        self._end = 0.0
        self._hold_from: float | None = None  # centerline s where the hold began

    @staticmethod
    def _off_line(ref, state) -> tuple[float, float, float]:
        """``(s, e, d)`` of a car (``state``: ``x, y, yaw, ...``): its centerline place and its
        offset from the racing line there."""
        s, e = ref.project_center(np.asarray(state[:2], dtype=float), float(state[2]))
        return float(s), float(e), float(e) - float(ref.raceline.offset_at(s))

    def _length(self, ref, car, d0: float, speed: float) -> float:
        """The shortest merge length for a car ``d0`` m off the line at ``speed``."""
        c = self.config
        a_lat = c.lateral_accel_fraction * (float(car.D_f) + float(car.D_r)) / float(car.m)
        return min(merge_length(d0, c.slope, c.radius_turning_radii * float(car.turning_radius),
                                max(speed, 0.0), a_lat),
                   c.max_track_fraction * float(ref.track.length))

    def _start(self, ref, car, s: float, d0: float, speed: float, yaw: float) -> None:
        length = self._length(ref, car, d0, speed)
        self.path = merge_path(ref.track, car, ref.raceline, s, d0, length, self.config.path, yaw=yaw)
        self._end = (s + length) % float(ref.track.length)

    def _start_rejoin(self, ref, car, s: float, d0: float, speed: float, yaw: float) -> None:
        """The rejoin path of the fastest profile among ``rejoin_length_factors`` (see
        :class:`GridMergeConfig`), judged by its slowest speed from the car to the end of the
        longest blend."""
        c = self.config
        L = float(ref.track.length)
        shortest = self._length(ref, car, d0, speed)
        cap = c.max_track_fraction * L
        lengths = sorted({min(shortest * f, cap) for f in c.rejoin_length_factors})
        start_speed = max(speed, 0.0) if c.rejoin_from_speed else None
        window = max(lengths)
        candidates = []
        for length in lengths:
            path = merge_path(ref.track, car, ref.raceline, s, d0, length, c.path, yaw=yaw, speed=start_speed)
            slowest = path.speed_ahead(s, window, max(2, int(window / c.path.step_m) + 1))
            candidates.append((length, path, slowest))
        best = max(v for _, _, v in candidates)
        length, path, _ = next(x for x in candidates if x[2] >= best - c.rejoin_speed_tolerance_mps)
        self.path = path
        self._end = (s + length) % L

    def step(self, ref, car, states, index: int, target) -> tuple[OffsetPath | None, float | None]:
        """``(path, hold)`` for this control step: the merge path to follow, or the centerline
        offset of the lane to hold, or neither (the merge is over, or there is none).

        ``ref`` is the tracker's :class:`~mjrace.control.reference.ReferencePath` (track,
        racing line, projection), ``states`` every car's ``x, y, yaw, ...``, ``target`` the
        planner's ``(e, v)`` or ``None``: a lane (finite ``e``) ends the merge."""
        if target is not None and math.isfinite(float(np.asarray(target)[0])):
            self.cancel()
            return None, None
        if not (self._pending or self.path is not None or self.hold is not None):
            return None, None
        if ref.raceline is None:
            self.cancel()
            return None, None
        L = float(ref.track.length)
        s, e, d_now = self._off_line(ref, states[index])
        if self.path is not None and (s - self._end) % L < 0.5 * L:
            self.cancel()  # past the end of the blend
            return None, None
        if abs(d_now) < self.config.min_offset_m and self.path is None:
            self.cancel()  # on the line already
            return None, None
        held = 0.0 if self._hold_from is None else (float(s) - self._hold_from) % L
        if held < self.config.max_hold_lengths * float(car.length) and blocks_merge(car, states, index, d_now, self.config):
            self._pending = False
            self.path = None
            if self.hold is None:
                self.hold, self._hold_from = float(e), float(s)
            return None, self.hold
        if self._pending or self.hold is not None:
            self._pending = False
            self.hold = None
            self._start(ref, car, float(s), d_now, float(states[index][3]), float(states[index][2]))
        return self.path, None

    def rejoin(self, ref, car, state) -> OffsetPath | None:
        """Start a merge path onto the racing line from where the car is now (``state``:
        ``x, y, yaw, vx, ...``), leaving along its heading at its speed: the way back to the line
        once :class:`~mjrace.control.side_by_side.SideBySide` lets go of a car it held beside a
        rival. ``None`` (and nothing started) when the car is on the line or the race has none."""
        self.cancel()
        if ref.raceline is None:
            return None
        s, _, d_now = self._off_line(ref, state)
        if abs(d_now) < self.config.min_offset_m:
            return None
        self._start_rejoin(ref, car, s, d_now, float(state[3]), float(state[2]))
        return self.path

    def follow(self, ref, car, observation) -> tuple[OffsetPath | None, float | None]:
        """``(path, hold)`` for a tracker's control step: a planner's path in ``observation``
        (an :class:`~mjrace.control.agent.AgentObservation`) ends the merge and is followed;
        otherwise :meth:`step`."""
        if observation.path is not None:
            self.cancel()
            return observation.path, None
        return self.step(ref, car, observation.states, observation.index, observation.target)

    def cancel(self) -> None:
        """The merge is over (a planner's lane or path takes over, or the car is on the line)."""
        self._pending = False
        self.path = None
        self.hold = None
        self._hold_from = None
