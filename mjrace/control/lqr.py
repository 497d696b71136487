"""Discrete LQR path tracker on the linearised dynamic bicycle (eq. 2), with a PI speed loop.

Lateral error model (single track, Rajamani's "error dynamics" with axle cornering stiffness
``C_a = B C D`` of each Pacejka tire, the slope of the magic formula at zero slip)::

    x = (e1, e1', e2, e2'),   u = delta,   disturbance  psi_ref' = v kappa

    e1'' = -(Cf + Cr)/(m v) e1' + (Cf + Cr)/m e2 + (Cr lr - Cf lf)/(m v) e2' + Cf/m delta
           + ((Cr lr - Cf lf)/(m v) - v) psi_ref'
    e2'' = (Cr lr - Cf lf)/(Iz v) e1' + (Cf lf - Cr lr)/Iz e2 - (Cf lf^2 + Cr lr^2)/(Iz v) e2'
           + Cf lf/Iz delta - (Cf lf^2 + Cr lr^2)/(Iz v) psi_ref'

``e1`` is the lateral error to the reference (positive left), ``e2`` the heading error. The
model is discretised with a zero-order hold at the control period and the gain ``K(v)`` of the
discrete LQR (``scipy.linalg.solve_discrete_are``) is cached on a speed grid and interpolated.
The feed-forward is the steady-state steering of the model in a turn of curvature ``kappa``
(with its steady-state heading error ``e2_ss``), so that ``delta = delta_ss - K (x - x_ss)``.

The reference is the racing line, or the centerline without one, or a planner lane: an
``AgentObservation.target = (e_target, v_target)`` is a lateral offset from the centerline (NaN:
the racing line) and a speed request (capped by the profile of the followed path). Throttle comes from the PI speed loop of :mod:`mjrace.control.reference`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm, solve_discrete_are

from mjrace.control.agent import AgentContext, AgentObservation, clip_action
from mjrace.control.grid_merge import GridMerge, GridMergeConfig
from mjrace.control.recovery import Recovery, RecoveryConfig
from mjrace.control.reference import FallbackSpeedConfig, ReferenceErrors, ReferencePath
from mjrace.control.side_by_side import LaneRequest, SideBySide, SideBySideConfig
from mjrace.control.speed_control import (
    CarFollowing,
    FrontSlipLimit,
    RearSlipGuard,
    SpeedController,
    SpeedControllerConfig,
)
from mjrace.errors import ConfigError
from mjrace.vehicle.tire import curriculum_tire


@dataclass(frozen=True)
class LQRConfig:
    """Weights and settings of the LQR tracker.

    Attributes:
        q_e1: state weight on the lateral error ``e1`` (1/m^2).
        q_e1_dot: weight on ``e1'`` ((s/m)^2).
        q_e2: weight on the heading error ``e2`` (1/rad^2).
        q_e2_dot: weight on ``e2'`` ((s/rad)^2).
        r_delta: input weight on the steering angle (1/rad^2).
        tire_t_s: tire curriculum scale whose cornering stiffness the model uses (1 = real).
        stiffness_factor: scale on the cornering stiffness ``B C D`` (below 1 accounts for the
            tire leaving its linear range at racing slip angles).
        v_grid_min: lowest speed of the gain grid, m/s (the model is singular at 0; below
            this the gain of ``v_grid_min`` is used).
        v_grid_step: spacing of the gain grid, m/s.
        lane_rate: fastest lateral motion of the lane reference when a planner changes lane,
            m/s (a step in the lane target becomes a ramp).
        lane_slope_length_m: the steepest lateral slope of that ramp (metres sideways per metre
            travelled) is this length over the car's smallest turning radius
            ``(l_f + l_r) / tan(delta_max)``, at most 1: a car with a wide turning circle (a
            full-size car leaving the grid) merges over a longer distance than a small one.
        merge: the path from the start grid onto the racing line
            (:class:`~mjrace.control.grid_merge.GridMerge`): from a standstill the LQR turns to
            full lock towards a line metres away, reaches it at 70 degrees and overshoots into
            the wall beyond it.
        side_by_side: leaving room for a rival alongside
            (:class:`~mjrace.control.side_by_side.SideBySide`): the reference (racing line,
            plan path or grid merge) is not followed into a rival that overlaps the car along
            the track; the car holds a lane beside it and, with the rival ahead, falls in
            behind it.
        speed: the longitudinal PI loop.
        fallback_speed: speed profile used without a racing line.
        recovery: the reverse manoeuvre that frees the car after a crash.
        slip_limit: the steering may ask the front tire for at most this multiple of its peak
            slip angle ``tan(pi / 2C) / B`` (beyond the peak the lateral force falls and the car
            ploughs on; a large LQR error otherwise commands full lock at speed); 0 disables.
        slip_limit_min_speed: below this speed (m/s) the slip limit and the rear slip guard do
            not apply.
        rear_slip_guard: beyond this fraction of the rear tire's peak slip the throttle is capped,
            down to ``-rear_slip_brake`` at the peak (:class:`~mjrace.control.speed_control.RearSlipGuard`;
            0 disables it).
        rear_slip_brake: the brake the guard asks for at the rear's peak slip.
        follow_time_headway_s: behind a car ahead in its own lane, the speed request keeps this
            much time plus ``follow_gap_lengths`` car lengths to it, falling to 0 at
            ``follow_min_gap_lengths`` (:class:`~mjrace.control.speed_control.CarFollowing`;
            0 disables it: the tracker then drives into a car on its reference).
        follow_gap_lengths: see ``follow_time_headway_s``.
        follow_min_gap_lengths: see ``follow_time_headway_s``.
        follow_range_lengths: cars further ahead than this many car lengths (plus the headway)
            are not followed.
        follow_lateral_widths: a car ahead is in the own lane when its lateral offset in the own
            body frame, or its offset from the followed reference where it is, is within this
            many car widths. 2: at 1.2 (0.54 m for `h2h`) `lqr` closed at 5-8 m/s on a leader
            braking 0.6-0.9 m beside its heading, both converging onto the racing line, and hit
            it (11 rear-end contacts in 100 generated-track pair races against `mcts-lqr`, which
            was pushed into the walls: 14 contacts); at 2, 1 and 3.
        follow_brake_fraction: behind a slower car the speed request is never more than the
            speed from which braking at this fraction of the rear tire's peak force over the
            mass ``D_r / m`` (the car brakes on its rear wheels) comes down to the leader's
            speed by the desired gap.
        follow_racing_fraction: a leader driving at least this fraction of the racing line's
            speed where it is (the reference's profile) is racing: the braking distance above
            is not kept to it, only the gap (:class:`~mjrace.control.speed_control.CarFollowing`).
    """

    q_e1: float = 1.0
    q_e1_dot: float = 0.0
    q_e2: float = 2.0
    q_e2_dot: float = 0.0
    r_delta: float = 6.0
    tire_t_s: float = 1.0
    stiffness_factor: float = 1.0
    v_grid_min: float = 2.0
    v_grid_step: float = 0.5
    lane_rate: float = 3.0
    lane_slope_length_m: float = 2.0
    merge: GridMergeConfig = field(default_factory=GridMergeConfig)
    side_by_side: SideBySideConfig = field(default_factory=SideBySideConfig)
    speed: SpeedControllerConfig = field(default_factory=SpeedControllerConfig)
    fallback_speed: FallbackSpeedConfig = field(default_factory=FallbackSpeedConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    slip_limit: float = 1.0
    slip_limit_min_speed: float = 5.0
    rear_slip_guard: float = 0.85
    rear_slip_brake: float = 0.5
    follow_time_headway_s: float = 0.3
    follow_gap_lengths: float = 2.0
    follow_min_gap_lengths: float = 1.2
    follow_range_lengths: float = 6.0
    follow_lateral_widths: float = 2.0
    follow_brake_fraction: float = 0.5
    follow_racing_fraction: float = 0.9

    def __post_init__(self) -> None:
        for name in ("q_e1", "q_e1_dot", "q_e2", "q_e2_dot"):
            if getattr(self, name) < 0:
                raise ConfigError(f"LQRConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.slip_limit < 0:
            raise ConfigError(f"LQRConfig.slip_limit must be >= 0, got {self.slip_limit}")
        for name in ("r_delta", "stiffness_factor", "v_grid_min", "v_grid_step", "lane_rate", "lane_slope_length_m",
                     "follow_brake_fraction", "follow_racing_fraction"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"LQRConfig.{name} must be > 0, got {getattr(self, name)}")


def error_model(car, v: float, cfg: LQRConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous ``(A, B, E)`` of the lateral error model at speed ``v`` (E: ``psi_ref'``)."""
    bf, cf_, df = curriculum_tire(car.B_f, car.C_f, car.D_f, cfg.tire_t_s)
    br, cr_, dr = curriculum_tire(car.B_r, car.C_r, car.D_r, cfg.tire_t_s)
    Cf = cfg.stiffness_factor * bf * cf_ * df
    Cr = cfg.stiffness_factor * br * cr_ * dr
    m, iz, lf, lr = float(car.m), float(car.I_z), float(car.l_f), float(car.l_r)
    A = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [0.0, -(Cf + Cr) / (m * v), (Cf + Cr) / m, (Cr * lr - Cf * lf) / (m * v)],
            [0.0, 0.0, 0.0, 1.0],
            [
                0.0,
                (Cr * lr - Cf * lf) / (iz * v),
                (Cf * lf - Cr * lr) / iz,
                -(Cf * lf**2 + Cr * lr**2) / (iz * v),
            ],
        ]
    )
    B = np.array([0.0, Cf / m, 0.0, Cf * lf / iz])
    E = np.array(
        [0.0, (Cr * lr - Cf * lf) / (m * v) - v, 0.0, -(Cf * lf**2 + Cr * lr**2) / (iz * v)]
    )
    return A, B, E


def discretise(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation of ``x' = A x + B u``."""
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A
    M[:n, n] = B
    Md = expm(M * dt)
    return Md[:n, :n], Md[:n, n]


class GainSchedule:
    """LQR gains ``K(v)`` and the steady-state feed-forward per unit curvature, on a speed grid."""

    def __init__(self, car, cfg: LQRConfig, dt: float):
        v_top = max(float(car.v_max), cfg.v_grid_min + cfg.v_grid_step)
        self.v = np.arange(cfg.v_grid_min, v_top + 1e-9, cfg.v_grid_step)
        Q = np.diag([cfg.q_e1, cfg.q_e1_dot, cfg.q_e2, cfg.q_e2_dot])
        R = np.array([[cfg.r_delta]])
        self.K = np.empty((len(self.v), 4))
        self.delta_ss = np.empty(len(self.v))  # per unit curvature
        self.e2_ss = np.empty(len(self.v))  # per unit curvature
        for i, v in enumerate(self.v):
            A, B, E = error_model(car, float(v), cfg)
            Ad, Bd = discretise(A, B, dt)
            P = solve_discrete_are(Ad, Bd[:, None], Q, R)
            Bc = Bd[:, None]
            self.K[i] = np.linalg.solve(R + Bc.T @ P @ Bc, Bc.T @ P @ Ad).ravel()
            # Steady state in a turn of unit curvature: e1 = e1' = e2' = 0, solve for e2, delta.
            M = np.array([[A[1, 2], B[1]], [A[3, 2], B[3]]])
            rhs = -E[[1, 3]] * v
            e2, dl = np.linalg.solve(M, rhs)
            self.e2_ss[i], self.delta_ss[i] = e2, dl

    def at(self, v: float) -> tuple[np.ndarray, float, float]:
        """``(K, delta_ss per kappa, e2_ss per kappa)`` at speed ``v`` (linear interpolation)."""
        vv = min(max(v, self.v[0]), self.v[-1])
        x = (vv - self.v[0]) / (self.v[1] - self.v[0])
        i = min(int(x), len(self.v) - 2)
        t = x - i
        K = (1 - t) * self.K[i] + t * self.K[i + 1]
        d = (1 - t) * self.delta_ss[i] + t * self.delta_ss[i + 1]
        e2 = (1 - t) * self.e2_ss[i] + t * self.e2_ss[i + 1]
        return K, float(d), float(e2)


def _requested_speed(target) -> float:
    """The speed of a planner's ``(e, v)`` target (NaN: none, or no target)."""
    return math.nan if target is None else float(target[1])


class LQRAgent:
    """Discrete LQR tracker of the racing line (or a planner lane) with a PI speed loop."""

    name = "lqr"

    def __init__(self, config: LQRConfig | None = None, **overrides):
        cfg = config or LQRConfig()
        if overrides:
            import dataclasses

            try:
                cfg = dataclasses.replace(cfg, **overrides)
            except TypeError as exc:
                raise ConfigError(f"LQRAgent: {exc}") from exc
        self.config = cfg
        self.ref: ReferencePath | None = None
        self._gains: GainSchedule | None = None
        self._lane: float | None = None
        self._side: SideBySide | None = None
        self.last_errors: ReferenceErrors | None = None

    def reset(self, context: AgentContext, seed: int | None = None) -> None:
        car = context.car
        self.car = car
        self.dt = float(context.control_dt)
        self.ref = ReferencePath(context.track, car, context.raceline, self.config.fallback_speed)
        self._gains = GainSchedule(car, self.config, self.dt)
        self.speed = SpeedController(car, self.config.speed, self.dt)
        self._slip = FrontSlipLimit(car, self.config.slip_limit, self.config.slip_limit_min_speed,
                                    self.config.tire_t_s)
        self._rear = RearSlipGuard(car, self.config.rear_slip_guard, self.config.rear_slip_brake,
                                   self.config.slip_limit_min_speed, self.config.tire_t_s)
        c = self.config
        self._follow = CarFollowing(car, c.follow_time_headway_s, c.follow_gap_lengths,
                                    c.follow_min_gap_lengths, c.follow_range_lengths, c.follow_lateral_widths,
                                    c.follow_brake_fraction * float(car.D_r) / float(car.m),
                                    c.follow_racing_fraction)
        self._r_min = float(car.turning_radius)
        self._lane_slope = min(1.0, self.config.lane_slope_length_m / self._r_min)
        self.recovery = Recovery(self.config.recovery)
        self._lane = None
        self._merge = GridMerge(self.config.merge)
        self._side = SideBySide(car, self.config.side_by_side, self.dt)

    def _lane_ref(self, target, state) -> tuple[float | None, float | None]:
        """The lane offset to track (``None``: the racing line) and the speed request.

        ``target = (e, v)``: follow the centerline offset ``e`` (a planner lane) at most at ``v``.
        ``e`` NaN: follow the racing line, at most at ``v`` (NaN: its profile). The lane reference
        moves at ``lane_rate`` m/s at most: into a lane it starts from where the car is, and back
        to the racing line it ramps to the line's offset before handing over to it.
        """
        assert self.ref is not None  # only called from act, after reset
        if target is None:
            e_t, v_t = math.nan, math.nan
        else:
            e_t, v_t = float(target[0]), float(target[1])
        v_out = v_t if math.isfinite(v_t) and v_t > 0 else None
        vx = max(float(state[3]), 1.0)
        step = min(self.config.lane_rate, self._lane_slope * vx) * self.dt
        if math.isfinite(e_t):
            if self._lane is None:
                self._lane = self.ref.project_center(np.asarray(state[:2], dtype=float), float(state[2]))[1]
            self._lane += min(max(e_t - self._lane, -step), step)
            return self._lane, v_out
        if self._lane is None or self.ref.raceline is None:
            self._lane = None
            return None, v_out
        s_c, _ = self.ref.project_center(np.asarray(state[:2], dtype=float), float(state[2]))
        e_line = float(self.ref.raceline.offset_at(s_c))
        if abs(e_line - self._lane) <= step:
            self._lane = None
            return None, v_out
        self._lane += min(max(e_line - self._lane, -step), step)
        return self._lane, v_out

    def _reference_offsets(self, path, target):
        """The followed reference's centerline offsets at centerline arc lengths (a function of
        an array): the plan path, the lane of ``target``, or the racing line (the centerline
        without one)."""
        assert self.ref is not None
        if path is not None:
            return path.offsets
        if target is not None and math.isfinite(float(target[0])):
            e_lane = float(target[0])
            return lambda s: np.full(np.shape(s), e_lane)
        if self.ref.raceline is not None:
            return self.ref.raceline.offset_at
        return np.zeros_like

    def _reference_speed(self, state, path, preview_s: float, samples: int) -> float:
        """The slowest speed of the followed reference's own profile over the braking preview
        from where the car is: the plan path's, or the racing line's (the centerline's
        fallback profile without one)."""
        assert self.ref is not None
        xy = np.asarray(state[:2], dtype=float)
        if path is not None:
            s_c, _ = self.ref.project_center(xy, float(state[2]))
            return float(path.speed_ahead(float(s_c), preview_s, samples))
        s_p, _ = self.ref.project_path(xy, float(state[2]))
        return self.ref.min_speed_ahead(float(s_p), preview_s, samples)

    def _side_by_side(self, observation: AgentObservation, path, target) -> LaneRequest | None:
        """The side-by-side guard's lane for this step (``None``: follow ``path`` / ``target``)."""
        assert self.ref is not None and self._side is not None
        if not self._side.config.enabled or (len(observation.states) < 2 and not self._side.active):
            return None
        st = observation.ego
        s_c, e_c = self.ref.project_center(np.asarray(st[:2], dtype=float), float(st[2]))
        psi_c = float(self.ref.track.heading_curvature_at(s_c)[0])
        rel = float(st[2]) - psi_c
        e_rate = float(st[3]) * math.sin(rel) + float(st[4]) * math.cos(rel)
        request = self._side.step(self.ref.track, observation.states, observation.index, observation.time,
                                  float(s_c), float(e_c), e_rate, self._reference_offsets(path, target))
        if request is not None and request.hold is not None and observation.path is None:
            self._merge.cancel()  # the grid merge: once beside a rival, back to the line from here
        return request

    def act(self, observation: AgentObservation) -> np.ndarray:
        if self.ref is None or self._gains is None:
            raise ConfigError("LQRAgent.act called before reset")
        st = observation.ego
        vx = float(st[3])
        scfg = self.config.speed
        target = observation.target
        path, hold = self._merge.follow(self.ref, self.car, observation)
        if hold is not None:  # a rival alongside: hold the lane (lane mode) for now, at the
            # lane's own speed profile (the racing line's, taken across, braked late and spun)
            v_req = _requested_speed(target)
            target = np.array([hold, v_req if math.isfinite(v_req) else float(self.car.v_max)])
        side = self._side_by_side(observation, path, target)
        on_line = observation.path is None and (target is None or not math.isfinite(float(target[0])))
        if side is not None and side.hold is None and on_line:
            # let go beside the racing line: back onto it along a merge path, whose speed
            # profile knows its bends (a lane pursuing the line at the line's speed slid wide)
            assert self._side is not None
            self._side.release()
            side, path = None, self._merge.rejoin(self.ref, self.car, st)
        lane_rate = 0.0
        lane: float | None
        v_target: float | None
        if side is not None:  # the guard's lane beside a rival (or on its way back)
            lane, lane_rate = side.lane, side.rate
            v_req = _requested_speed(target)
            # a finite speed request: the lane's own curvature limits it (ReferencePath.errors),
            # and so does the reference it goes back to (a hold beside an S-bend of the racing
            # line left the car 50 % too fast for it on release)
            v_target = min(v_req if math.isfinite(v_req) else math.inf, side.v_cap, float(self.car.v_max),
                           self._reference_speed(st, path, max(vx, 0.0) * scfg.preview_time, scfg.preview_samples))
            path, self._lane = None, None
        elif path is not None:  # a plan path (or the grid merge): its own lateral reference
            lane, v_target = None, None if target is None or not math.isfinite(float(target[1])) else float(target[1])
            self._lane = None
        else:
            lane, v_target = self._lane_ref(target, st)
        err = self.ref.errors(
            st, lane_offset=lane, v_target=v_target, preview_s=max(vx, 0.0) * scfg.preview_time,
            preview_samples=scfg.preview_samples, path=path, lane_rate=lane_rate,
        )
        self.last_errors = err
        backing = self.recovery.action(observation.time, vx, err.e2)
        if backing is not None:
            return clip_action(backing)
        K, d_per_k, e2_per_k = self._gains.at(max(vx, 0.0))
        x = np.array([err.e1, err.e1_dot, err.e2 - e2_per_k * err.kappa, err.e2_dot])
        delta = d_per_k * err.kappa - float(K @ x)
        delta = self._slip.clamp(delta, vx, float(st[4]), float(st[5]))
        steer = delta / float(self.car.delta_max)
        v_ref = self._follow.cap(max(err.v_ref * scfg.speed_factor, scfg.min_speed), observation.states,
                                 observation.index, self.ref.track, self._reference_offsets(path, target),
                                 self.ref.center_speed)
        throttle = self._rear.cap(self.speed.throttle(vx, v_ref), vx, float(st[4]), float(st[5]))
        return clip_action([throttle, steer])
