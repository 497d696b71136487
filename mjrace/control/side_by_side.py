"""Side by side: a tracker leaves room for a rival alongside instead of steering into it.

From a side-by-side grid the two cars reach the first corner level, and each one's reference
(the racing line, a planner's path, the grid merge) runs across the other's lane to the apex.
:class:`~mjrace.control.speed_control.CarFollowing` only brakes for a car *ahead* in the own
lane, so the car behind by half a length turned in, found the rival in its lane a step later,
braked to a standstill at full lock and slid into it: 30 of the 33 pair races with a contact on
50 generated tracks (``mcts-lqr`` against ``lqr``, ``h2h``) had it in the first 2.5 s.

:class:`SideBySide` looks at each rival that overlaps the car along the track and at where the
followed reference puts the car over the next ``horizon_s``. When the reference comes closer to the rival than ``1 + clearance_widths`` car
widths centre to centre (or crosses its lane), and closer than the car is now, the car holds a
lane that keeps that distance (on the road, ``edge_margin_m`` inside its boundary), and, when
the rival is ahead and the car is not passing it (faster by ``pass_margin_mps``), lifts to
``yield_fraction`` of the rival's speed, so that it falls in behind it and merges there. The car
ahead (or passing) keeps its speed and its lane until it is clear and merges in front. Racing rules ask the same of a driver: leave a car's width to a car alongside.

While it holds, the guard drives a lane of its own (:class:`HeldLane`): it starts where the car
is, moving sideways as fast as the car is, and follows the reference's offset a little ahead
(``lane_time_constant_s``) but never past the held line, its sideways speed and acceleration
bounded; the tracker follows it with its heading as feed-forward, so that taking over from a
path at an angle does not jerk the wheel. Once the rival is clear (``release_lengths``, more
than the ``alongside_lengths`` that start a hold, so that the guard does not flicker) the same
lane pursues the reference until it is on it and moving with it, and hands the car back
(:class:`~mjrace.control.lqr.LQRAgent`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mjrace.control.frenet import project_hinted
from mjrace.errors import ConfigError


@dataclass(frozen=True)
class SideBySideConfig:
    """When a tracker leaves room for a rival alongside (see the module docstring).

    Attributes:
        enabled: ``False`` turns the guard off (the tracker follows its reference into a rival
            alongside, as before).
        alongside_lengths: a rival whose centre is within this many car lengths of the car's
            centre along the track overlaps it (a rival further ahead in the own lane is
            :class:`~mjrace.control.speed_control.CarFollowing`'s).
        horizon_s: how far ahead in time the reference is looked at.
        samples: points on the reference over the horizon.
        clearance_widths: the free space kept between the cars' sides, in car widths (centre to
            centre: ``1 + clearance_widths`` widths).
        yield_fraction: a car with the rival ahead of it (by any margin) and not faster than it
            by ``pass_margin_mps`` asks for at most this fraction of the rival's speed while the
            guard holds it.
        pass_margin_mps: a car behind that is this much faster than the rival is passing it:
            it holds its lane beside the rival and keeps its speed.
        edge_margin_m: the held lane keeps the car's side this far inside the road's boundary.
        search_radius_lengths: rivals further than this many car lengths away (straight-line
            distance) are not looked at (saves their projection onto the track).
        release_lengths: a hold ends when the rival is this many car lengths away along the
            track.
        lane_time_constant_s: the held lane pursues the reference's offset this far ahead in
            time, closing the distance at 1 / this rate.
        lane_rate_mps: the held lane's fastest sideways motion towards a hold, m/s; on the way
            back, its fastest closing speed on the reference (relative to the reference's own).
        lane_accel_fraction: the held lane's sideways acceleration is at most this fraction of
            the car's grip ``(D_f + D_r) / m``.
        handover_m: the lane hands the car back to the reference when it is this close to it...
        handover_rate_mps: ...and moves sideways within this of the reference's own rate.
        max_return_s: ...or at the latest this long after the hold ended.
    """

    enabled: bool = True
    alongside_lengths: float = 1.3
    horizon_s: float = 0.6
    samples: int = 6
    clearance_widths: float = 1.0
    yield_fraction: float = 0.9
    pass_margin_mps: float = 1.0
    edge_margin_m: float = 0.2
    search_radius_lengths: float = 8.0
    release_lengths: float = 2.0
    lane_time_constant_s: float = 0.3
    lane_rate_mps: float = 3.0
    lane_accel_fraction: float = 0.5
    handover_m: float = 0.05
    handover_rate_mps: float = 0.3
    max_return_s: float = 3.0

    def __post_init__(self) -> None:
        for name in ("alongside_lengths", "horizon_s", "search_radius_lengths", "lane_time_constant_s",
                     "lane_rate_mps", "lane_accel_fraction", "handover_m", "handover_rate_mps",
                     "max_return_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"SideBySideConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("clearance_widths", "edge_margin_m", "pass_margin_mps"):
            if getattr(self, name) < 0:
                raise ConfigError(f"SideBySideConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.samples < 1:
            raise ConfigError(f"SideBySideConfig.samples must be >= 1, got {self.samples}")
        if self.release_lengths < self.alongside_lengths:
            raise ConfigError(f"SideBySideConfig.release_lengths ({self.release_lengths}) must be >= "
                              f"alongside_lengths ({self.alongside_lengths})")
        if not 0 <= self.yield_fraction <= 1:
            raise ConfigError(f"SideBySideConfig.yield_fraction must be in [0, 1], got {self.yield_fraction}")


@dataclass(frozen=True)
class SideBySideHold:
    """Who the car leaves room for, in one control step.

    Attributes:
        lane: the held line: the centerline offset (m, positive left) the car keeps to its side.
        side: ``+1`` when the rival is to the left of the car, ``-1`` to the right.
        v_cap: speed request cap (m/s; ``inf`` when the rival is behind).
        rival: index of the rival it leaves room for.
    """

    lane: float
    side: float
    v_cap: float
    rival: int


@dataclass(frozen=True)
class LaneRequest:
    """What the tracker follows in one control step while the guard has the car.

    Attributes:
        lane: centerline offset of the lane (m, positive left).
        rate: the lane's sideways speed (m/s, positive left): the tracker's heading
            feed-forward.
        v_cap: speed request cap (m/s; ``inf``: the lane's own profile).
        hold: the hold this step (``None``: returning to the reference).
    """

    lane: float
    rate: float
    v_cap: float
    hold: SideBySideHold | None


class SideBySide:
    """The side-by-side guard of one tracker (see the module docstring); one per agent and race.

    Args:
        car: the car's parameters (``length``, ``width``, grip ``D_f``, ``D_r``, ``m``).
        config: the guard's settings.
        dt: the control period, s.
    """

    def __init__(self, car, config: SideBySideConfig, dt: float) -> None:
        self.config = config
        self.length = float(car.length)
        self.width = float(car.width)
        self.dt = float(dt)
        self.lane_accel = config.lane_accel_fraction * (float(car.D_f) + float(car.D_r)) / float(car.m)
        self._times = config.horizon_s * np.linspace(0.0, 1.0, config.samples + 1)  # over the horizon
        self._hints: dict[int, float] = {}
        self.hold: SideBySideHold | None = None  # the hold of the last step
        self._lane: float | None = None  # the guard's lane while it has the car
        self._rate = 0.0
        self._released_at: float | None = None

    @property
    def active(self) -> bool:
        """The guard has the car (holding, or returning it to the reference)."""
        return self._lane is not None

    def reset(self) -> None:
        """Forget the rivals' projection hints and any hold (a new race)."""
        self._hints = {}
        self.hold = None
        self._lane = None
        self._rate = 0.0
        self._released_at = None

    def release(self) -> None:
        """Hand the car back now (the tracker rejoins its reference another way)."""
        self._lane, self._rate, self._released_at = None, 0.0, None

    def _radius(self, v: float) -> float:
        """Straight-line distance within which rivals are looked at, for a car at ``v``."""
        return self.config.search_radius_lengths * self.length + self.config.horizon_s * v

    def _road(self, track, s: float) -> tuple[float, float]:
        """The centerline offsets between which the car's sides stay ``edge_margin_m`` inside
        the road at ``s``."""
        w_left, w_right = track.widths_at(s)
        half = 0.5 * self.width + self.config.edge_margin_m
        return -(float(w_right) - half), float(w_left) - half

    def _project(self, track, j: int, x: float, y: float, yaw: float) -> tuple[float, float]:
        s, e = project_hinted(track, x, y, yaw, self._hints.get(j))
        self._hints[j] = s
        return s, e

    def check(self, track, states, index: int, s_i: float, e_i: float,
              reference: Callable[[np.ndarray], np.ndarray]) -> SideBySideHold | None:
        """The hold for car ``index`` at centerline ``(s_i, e_i)``, or ``None`` when no rival
        alongside is in the way of ``reference`` (the followed reference's centerline offsets
        at an array of centerline arc lengths). ``states``: every car's ``x, y, yaw, vx, ...``.
        The rival of the last step's hold counts as alongside out to ``release_lengths``."""
        c = self.config
        if not c.enabled or len(states) < 2:
            return None
        x, y, yaw, vx = (float(v) for v in states[index][:4])
        L = float(track.length)
        v_i = max(vx, 0.0)
        gap = (1.0 + c.clearance_widths) * self.width
        radius = self._radius(v_i)
        held = None if self.hold is None else self.hold.rival
        best: SideBySideHold | None = None
        best_ds = math.inf
        ahead: np.ndarray | None = None  # the reference's offsets over the horizon
        times = self._times
        for j, other in enumerate(states):
            if j == index:
                continue
            xj, yj, yaw_j, vx_j = (float(v) for v in other[:4])
            if math.hypot(xj - x, yj - y) > radius:
                self._hints.pop(j, None)  # far away: the hint goes stale
                continue
            s_j, e_j = self._project(track, j, xj, yj, yaw_j)
            ds = (s_j - s_i + 0.5 * L) % L - 0.5 * L  # > 0: the rival is ahead
            v_j = max(vx_j, 0.0)
            reach = (c.release_lengths if j == held else c.alongside_lengths) * self.length
            if abs(ds) >= reach:
                continue  # not alongside: a rival ahead in the lane is CarFollowing's
            side = 1.0 if e_j >= e_i else -1.0  # the rival is to the left (+1) or right
            now = side * (e_j - e_i)  # lateral distance to it now
            limit = min(gap, now)
            if ahead is None:
                ahead = np.asarray(reference(s_i + v_i * times), dtype=float)
            # over the horizon, where the two still overlap along the track (a car passing at a
            # few m/s more is clear of the rival before its reference gets there)
            overlap = np.abs(ds + (v_j - v_i) * times) < reach
            if not overlap.any():
                continue
            closest = float(np.min(side * (e_j - ahead[overlap])))
            if closest >= limit - 1e-3:
                continue  # the reference keeps its distance (or opens it)
            lane = e_j - side * gap
            lo, hi = self._road(track, s_i)
            lane = min(max(lane, lo), hi)
            # behind and not faster: fall in behind it; faster: the pass goes on, beside it
            v_cap = c.yield_fraction * v_j if ds > 0 and v_i < v_j + c.pass_margin_mps else math.inf
            if abs(ds) < best_ds:
                best, best_ds = SideBySideHold(lane, side, v_cap, j), abs(ds)
        return best

    def step(self, track, states, index: int, time: float, s_i: float, e_i: float, e_rate: float,
             reference: Callable[[np.ndarray], np.ndarray]) -> LaneRequest | None:
        """One control step of the guard: the lane to follow, or ``None`` when the car follows
        ``reference`` itself. ``e_rate``: the car's sideways speed relative to the centerline
        (m/s, positive left); the rest as in :meth:`check`."""
        c = self.config
        hold = self.check(track, states, index, s_i, e_i, reference)
        self.hold = hold
        if hold is None and self._lane is None:
            return None
        if self._lane is None:  # a hold begins: the lane starts where the car is, as it moves
            self._lane, self._rate = e_i, e_rate
        v_i = max(float(states[index][3]), 1.0)
        look = s_i + v_i * c.lane_time_constant_s
        pts = np.array([s_i, look])
        e_now, e_look = (float(v) for v in reference(pts))
        if hold is not None:
            self._released_at = None
            bound = hold.lane
            e_look = min(e_look, bound) if hold.side > 0 else max(e_look, bound)
        else:
            if self._released_at is None:
                self._released_at = time
            ref_rate = (e_look - e_now) / c.lane_time_constant_s
            if (abs(self._lane - e_now) < c.handover_m and abs(self._rate - ref_rate) < c.handover_rate_mps) \
                    or time - self._released_at > c.max_return_s:
                self.release()
                return None
        if hold is not None:  # towards the held lane at a bounded sideways speed
            want = min(max((e_look - self._lane) / c.lane_time_constant_s, -c.lane_rate_mps), c.lane_rate_mps)
        else:  # on the way back: the reference's own sideways speed plus a bounded closing speed;
            # bounded absolutely, the lane could not catch a racing line crossing the track at
            # 6 m/s and was let go after max_return_s 1.4 m off it (full lock at 20 m/s, a spin)
            want = ref_rate + min(max((e_now - self._lane) / c.lane_time_constant_s, -c.lane_rate_mps),
                                  c.lane_rate_mps)
        dv = self.lane_accel * self.dt
        self._rate += min(max(want - self._rate, -dv), dv)
        self._lane += self._rate * self.dt
        # on the road: a lane started at the car's sideways speed must not carry it to the wall
        lo, hi = self._road(track, s_i)
        if self._lane < lo or self._lane > hi:
            self._lane = min(max(self._lane, lo), hi)
            self._rate = 0.0
        return LaneRequest(self._lane, self._rate, math.inf if hold is None else hold.v_cap, hold)
