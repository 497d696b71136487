"""Pure-pursuit follower of the racing line (or centerline, or a planner lane).

Geometry: the target point lies a look-ahead distance ``L_d = clip(k_v vx + L_0, L_min, L_max)``
ahead along the reference; with ``alpha`` the angle from the car's heading to the target point
and ``L = l_f + l_r`` the wheelbase, the steering is the bicycle arc through it::

    delta = atan(2 L sin(alpha) / L_d)

Throttle comes from the PI loop on the speed profile (scaled by ``speed.speed_factor``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from mjrace.control.agent import AgentContext, AgentObservation, clip_action
from mjrace.control.grid_merge import GridMerge, GridMergeConfig
from mjrace.control.recovery import Recovery, RecoveryConfig
from mjrace.control.reference import FallbackSpeedConfig, ReferenceErrors, ReferencePath
from mjrace.control.speed_control import (
    FrontSlipLimit,
    RearSlipGuard,
    SpeedController,
    SpeedControllerConfig,
)
from mjrace.errors import ConfigError


@dataclass(frozen=True)
class PurePursuitConfig:
    """Settings of the pure-pursuit agent.

    Attributes:
        lookahead_gain: look-ahead seconds: ``L_d`` grows by this many metres per m/s.
        lookahead_offset: look-ahead at standstill before clipping, metres.
        lookahead_min: smallest look-ahead, metres.
        lookahead_max: largest look-ahead, metres.
        speed: the longitudinal PI loop; its ``speed_factor`` scales the profile (pure pursuit
            cuts corners, so it is below 1 by default).
        fallback_speed: speed profile used without a racing line.
        recovery: the reverse manoeuvre that frees the car after a crash.
        slip_limit: the steering may ask the front tire for at most this multiple of its peak
            slip angle (:class:`~mjrace.control.speed_control.FrontSlipLimit`; 0: no limit). Pure
            pursuit knows nothing of tire slip: without it, the full-lock corrections at speed
            spun the car on ``test-0`` from the grid (first lap 38.7 s, 16 wall contacts; with
            it 14.6 s, 3 contacts; from the centerline 11.46 s, no contact, either way).
        slip_limit_min_speed: below this speed (m/s) the slip limit and the rear slip guard do
            not apply.
        rear_slip_guard: beyond this fraction of the rear tire's peak slip the throttle is
            capped, down to ``-rear_slip_brake`` at the peak
            (:class:`~mjrace.control.speed_control.RearSlipGuard`, as the LQR's; 0 disables
            it). Pure pursuit steers for a point, not for a yaw rate: at full throttle out of a
            bend the rear tire saturated and the car spun (vy 7 m/s at 11 m/s).
        rear_slip_brake: the brake the guard asks for at the rear's peak slip.
        merge: the path from the start grid onto the racing line
            (:class:`~mjrace.control.grid_merge.GridMerge`, as the LQR's).
        aim_margin_m: the look-ahead point on the racing line is moved inwards where it comes
            closer than the car's half width plus this to a boundary. The line keeps only
            half its width (the car's plus a small margin) from the boundary, enough for the
            LQR, which tracks it within centimetres; pure pursuit swings some tens of
            centimetres about it and touched the wall wherever the line ran along one (a
            generated track's first straight: 49 wall contacts, time limit).
    """

    lookahead_gain: float = 0.12
    lookahead_offset: float = 0.8
    lookahead_min: float = 1.2
    lookahead_max: float = 12.0
    speed: SpeedControllerConfig = field(
        default_factory=lambda: SpeedControllerConfig(speed_factor=0.8)
    )
    fallback_speed: FallbackSpeedConfig = field(default_factory=FallbackSpeedConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    slip_limit: float = 1.0
    slip_limit_min_speed: float = 5.0
    rear_slip_guard: float = 0.85
    rear_slip_brake: float = 0.5
    merge: GridMergeConfig = field(default_factory=GridMergeConfig)
    aim_margin_m: float = 0.4

    def __post_init__(self) -> None:
        if self.aim_margin_m < 0:
            raise ConfigError(f"PurePursuitConfig.aim_margin_m must be >= 0, got {self.aim_margin_m}")
        if self.slip_limit < 0:
            raise ConfigError(f"PurePursuitConfig.slip_limit must be >= 0, got {self.slip_limit}")
        if not 0 < self.lookahead_min <= self.lookahead_max:
            raise ConfigError(
                "PurePursuitConfig: need 0 < lookahead_min <= lookahead_max, got "
                f"{self.lookahead_min} and {self.lookahead_max}"
            )
        if self.lookahead_gain < 0:
            raise ConfigError(
                f"PurePursuitConfig.lookahead_gain must be >= 0, got {self.lookahead_gain}"
            )


class PurePursuitAgent:
    """Pure pursuit on the racing line (centerline without one; a planner lane when set)."""

    name = "pure-pursuit"

    def __init__(self, config: PurePursuitConfig | None = None, **overrides):
        cfg = config or PurePursuitConfig()
        if overrides:
            try:
                cfg = dataclasses.replace(cfg, **overrides)
            except TypeError as exc:
                raise ConfigError(f"PurePursuitAgent: {exc}") from exc
        self.config = cfg
        self.ref: ReferencePath | None = None
        self.last_errors: ReferenceErrors | None = None

    def reset(self, context: AgentContext, seed: int | None = None) -> None:
        self.car = context.car
        self.dt = float(context.control_dt)
        self.ref = ReferencePath(
            context.track, self.car, context.raceline, self.config.fallback_speed
        )
        self.speed = SpeedController(self.car, self.config.speed, self.dt)
        self.recovery = Recovery(self.config.recovery)
        c = self.config
        self._slip = FrontSlipLimit(self.car, c.slip_limit, c.slip_limit_min_speed)
        self._rear = RearSlipGuard(self.car, c.rear_slip_guard, c.rear_slip_brake, c.slip_limit_min_speed)
        self._merge = GridMerge(c.merge)
        self._aim_hint: float | None = None

    def act(self, observation: AgentObservation) -> np.ndarray:
        if self.ref is None:
            raise ConfigError("PurePursuitAgent.act called before reset")
        cfg = self.config
        st = observation.ego
        x, y, yaw, vx = (float(v) for v in st[:4])
        target = observation.target
        lane = None if target is None or not math.isfinite(float(target[0])) else float(target[0])
        v_target = None
        if target is not None and math.isfinite(float(target[1])) and float(target[1]) > 0:
            v_target = float(target[1])
        scfg = cfg.speed
        path, hold = self._merge.follow(self.ref, self.car, observation)  # a plan's path, or the merge's
        if hold is not None:  # a rival alongside: hold the lane for now
            lane = hold
        err = self.ref.errors(
            st,
            lane_offset=None if path is not None else lane,
            v_target=v_target,
            preview_s=max(vx, 0.0) * scfg.preview_time,
            preview_samples=scfg.preview_samples,
            path=path,
        )
        self.last_errors = err
        backing = self.recovery.action(observation.time, vx, err.e2)
        if backing is not None:
            return clip_action(backing)
        ld = min(
            max(cfg.lookahead_gain * max(vx, 0.0) + cfg.lookahead_offset, cfg.lookahead_min),
            cfg.lookahead_max,
        )
        if path is not None:
            p = self.ref.track.to_cartesian(err.s + ld, path.at(err.s + ld)[0])
        elif lane is None:
            p = self._inside(self.ref.path.xy(err.s + ld))
        else:
            p = self.ref.track.to_cartesian(err.s + ld, lane)
        dx, dy = float(p[0]) - x, float(p[1]) - y
        alpha = math.atan2(dy, dx) - yaw
        dist = max(math.hypot(dx, dy), 1e-6)
        wheelbase = float(self.car.l_f) + float(self.car.l_r)
        delta = math.atan2(2.0 * wheelbase * math.sin(alpha), dist)
        delta = self._slip.clamp(delta, vx, float(st[4]), float(st[5]))
        v_ref = max(err.v_ref * scfg.speed_factor, scfg.min_speed)
        throttle = self._rear.cap(self.speed.throttle(vx, v_ref), vx, float(st[4]), float(st[5]))
        return clip_action([throttle, delta / float(self.car.delta_max)])

    def _inside(self, p: np.ndarray) -> np.ndarray:
        """The look-ahead point ``p`` on the racing line, moved along the road's normal to at
        least the car's half width plus ``aim_margin_m`` inside both boundaries."""
        assert self.ref is not None  # act() checked
        track = self.ref.track
        s = e = math.nan
        if self._aim_hint is not None:
            s, e = track.project_near(float(p[0]), float(p[1]), self._aim_hint)
        back = track.to_cartesian(s, e) if math.isfinite(s) else None
        if back is None or math.hypot(float(back[0] - p[0]), float(back[1] - p[1])) > 1e-3:
            s_arr, e_arr = track.to_frenet(np.asarray(p, dtype=float)[None, :])  # no hint, or a stale one
            s, e = float(np.ravel(s_arr)[0]), float(np.ravel(e_arr)[0])
        self._aim_hint = s
        keep = 0.5 * float(self.car.width) + self.config.aim_margin_m
        wl, wr = track.widths_at(s)
        hi, lo = wl - keep, -wr + keep
        if lo <= e <= hi or lo > hi:
            return p
        return track.to_cartesian(s, min(max(e, lo), hi))
