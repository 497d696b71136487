"""Second-order control barrier function (CBF) shield on the track walls (paper eq. 5).

The shield takes the command ``u_ref = [throttle d, steering]`` (normalised, in ``[-1, 1]``) of
any agent and returns the closest command ``u`` that keeps the car off the left and right walls,
by solving a tiny QP with OSQP every control step.

Barriers (``e`` positive to the LEFT, see :mod:`mjrace.tracks.track`)::

    h_left  = w_left(s)  - margin - e_c,left         (distance of the left-most corner to the left wall)
    h_right = w_right(s) - margin + e_c,right        (distance of the right-most corner to the right wall)

where ``e_c = e + a sin(mu) + b cos(mu)`` is the lateral offset of a chassis corner at body
position ``(a, b)`` and ``mu = yaw - theta_ref`` is the heading error to the centerline. The
condition enforced (DESIGN.md's reading of eq. 5, lambdas as time constants) is::

    psi = lambda1 lambda2 h'' + (lambda1 + lambda2) h' + h >= 0,   C = max(0, -psi)

``h''`` depends on the command through the body accelerations ``(vx', vy', omega')`` of the
dynamic bicycle (eq. 2), nonlinearly in steering. The shield linearises ``psi`` in ``u`` around
the linearisation point and solves::

    min_{u, sl, sr}  K_viol (sl^2 + sr^2) + w_d (d - d_ref)^2 + w_s (s - s_ref)^2
    s.t.             psi_lin,left(u)  + sl >= 0,   psi_lin,right(u) + sr >= 0,
                     -1 <= d, s <= 1,   sl, sr >= 0

which is exactly ``min K_viol (C_l^2 + C_r^2) + |u - u_ref|^2`` for the linearised ``psi``. The
QP is set up once with a fixed sparsity pattern and only its vectors and matrix values are
updated and warm-started afterwards.

Two additions make the continuous-time condition work on the sampled, saturating car (both are
documented in ``docs/control.md`` with measurements):

* **Sampled-data condition.** The command is held for a control period ``T``. At speed the yaw
  rate, which a second-order barrier cannot see being built up (steering reaches ``e`` through
  ``omega`` with relative degree three), grows so much within one hold that the car can reach
  the wall between two checks. The shield therefore enforces ``psi >= 0`` both now and at the
  state predicted at the end of the hold (one explicit Euler step of eq. 2 with ``u`` held),
  with the same slack per wall.
* **Linearisation point.** At full lock the tire is saturated and the local derivative of
  ``psi`` with respect to steering is near zero or of the wrong sign, so linearising at
  ``u_ref`` returns ``u_ref``. The shield scans a coarse steering grid (throttle in closed form,
  ``psi`` being nearly affine in it), starts from the best grid point and re-linearises at each
  new solution (``sqp_iterations``), keeping the best iterate under the true (nonlinear)
  objective.

**Evaluation.** With the built-in eq. 2 model everything the rows need that does not depend on
the command is computed once per call (:meth:`mjrace.control.cbf_rows.BarrierRows.prepare`): the Frenet rates, the
corners' offsets and their sines and cosines now and at the end of the hold (``e`` and ``mu``
at the end of the hold are those of the Euler step, which do not depend on ``u``). A row set
for one command then costs two :func:`~mjrace.vehicle.dynamics.body_forces` calls and a few
dozen flops, with the very operations of the straightforward evaluation (the same bits). The
derivatives ``d psi / d u`` are analytic (:func:`~mjrace.vehicle.dynamics.body_forces_jvp`
chained through the Euler step and the Frenet kinematics, forward mode in the two command
directions) instead of finite differences. A user-supplied acceleration model, or
``reference=True``, uses the straightforward evaluation and one-sided finite differences
(``CBFConfig.fd_step``). OSQP is driven through its solver object's ``update_data_vec`` /
``update_data_mat`` / ``solve`` (what :meth:`osqp.OSQP.update` and ``solve`` call, without their
argument copies and result objects).

The lambdas decay with the curriculum time scale ``t_s`` as ``lambda_i = lambda_i0 (1 - t_s)``
(eq. 6): at ``t_s = 1`` the condition becomes ``h >= 0``, which does not depend on ``u``, and the
shield passes every command through.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp

from mjrace.control.agent import clip_action
from mjrace.control.cbf_config import CBFConfig
from mjrace.control.cbf_rows import BarrierRows, Local
from mjrace.control.frenet import FrenetTable, wrap_angle
from mjrace.errors import ConfigError
from mjrace.vehicle.dynamics import body_forces, model_coeffs

# OSQP statuses whose x is usable: solved, solved inaccurate, max iterations reached.
_USABLE_STATUS = (1, 2, 7)

AccelFn = Callable[[np.ndarray, np.ndarray, Any, float], Any]


ScalarAcc = Callable[[float, float, float, float, float], tuple[float, float, float]]


@dataclass
class CBFShield:
    """Wall-constraint CBF shield for one car on one track.

    Args:
        track: the :class:`~mjrace.tracks.Track` (walls at ``e = w_left`` and ``e = -w_right``).
        car_params: the car's parameters (``delta_max``, ``width``, ``length`` and the eq. 2
            coefficients used by the acceleration model).
        config: shield parameters.
        accelerations: the body-acceleration model ``f(state, [d, delta_rad], params, t_s) ->
            (vx', vy', omega')``; ``None`` uses eq. 2 of :mod:`mjrace.vehicle.dynamics` through
            its scalar fast path (the very forces the MuJoCo car is driven by).
        control_dt: control period, seconds (the hold time unless ``config.hold_time`` is set).
        t_s_init: initial curriculum time scale (see :meth:`set_t_s`).
        tire_t_s_init: initial tire time scale (``None``: same as ``t_s_init``).
        reference: evaluate the rows the straightforward way and linearise them by finite
            differences (``config.fd_step``) also for the built-in model: the method a
            user-supplied ``accelerations`` model gets, kept to check and time the fast path.
    """

    track: Any
    car_params: Any
    config: CBFConfig = field(default_factory=CBFConfig)
    accelerations: AccelFn | None = None
    control_dt: float = 0.02
    t_s_init: float = 0.0
    tire_t_s_init: float | None = None
    reference: bool = False

    def __post_init__(self) -> None:
        cfg = self.config
        self.hold = float(self.control_dt if cfg.hold_time is None else cfg.hold_time)
        if not (math.isfinite(self.hold) and self.hold >= 0):
            raise ConfigError(f"CBF hold time must be finite and >= 0, got {self.hold}")
        self._delta_max = float(self.car_params.delta_max)
        half_l = 0.5 * float(self.car_params.length)
        half_w = 0.5 * float(self.car_params.width)
        self._corners: tuple[tuple[float, float], ...]
        if cfg.footprint == "corners":
            self._corners = (
                (half_l, half_w),
                (half_l, -half_w),
                (-half_l, half_w),
                (-half_l, -half_w),
            )
        else:
            self._corners = ((0.0, half_w), (0.0, -half_w))
        self._s_hint: float | None = None
        self._fast = BarrierRows(self.hold, self._delta_max)
        self._table = FrenetTable(self.track)
        self._scan_grid = tuple(float(v) for v in np.linspace(-1.0, 1.0, cfg.scan_points))
        self.set_t_s(self.t_s_init, self.tire_t_s_init)
        self._setup_qp()
        self.last_info: dict[str, Any] = {}

    # ------------------------------------------------------------------ configuration
    def set_t_s(self, t_s: float, tire_t_s: float | None = None) -> None:
        """Set the curriculum time scale: ``lambda_i = lambda_i0 (1 - t_s)`` (eq. 6).

        ``tire_t_s`` is the time scale of the tire model (eq. 4) the shield predicts with; it
        follows ``t_s`` unless given (give it when the world's tires are set independently).
        """
        t = float(min(max(t_s, 0.0), 1.0))
        self.t_s = t
        self.tire_t_s = t if tire_t_s is None else float(min(max(tire_t_s, 0.0), 1.0))
        self.lambda1 = self.config.lambda1_0 * (1.0 - t)
        self.lambda2 = self.config.lambda2_0 * (1.0 - t)
        self._acc = self._make_acc()
        self._analytic = self.accelerations is None and not self.reference
        self._fast.configure(model_coeffs(self.car_params, self.tire_t_s), self.lambda1, self.lambda2)

    def reset(self) -> None:
        """Forget the projection hint and the warm start (new episode)."""
        self._s_hint = None
        self._setup_qp()

    def _make_acc(self) -> ScalarAcc:
        """Scalar ``(vx, vy, omega, d, delta) -> (vx', vy', omega')`` for the current tire t_s."""
        params, t_s = self.car_params, self.tire_t_s
        if self.accelerations is None:
            c = model_coeffs(params, t_s)
            m, iz = c[0], c[1]

            def acc(vx: float, vy: float, w: float, d: float, delta: float):
                fx, fy, mz = body_forces(c, vx, vy, w, d, delta)
                return fx / m + vy * w, fy / m - vx * w, mz / iz

            return acc
        fn = self.accelerations

        def acc_user(vx: float, vy: float, w: float, d: float, delta: float):
            a = np.asarray(
                fn(np.array([0.0, 0.0, 0.0, vx, vy, w]), np.array([d, delta]), params, t_s),
                dtype=float,
            ).reshape(-1)
            return float(a[0]), float(a[1]), float(a[2])

        return acc_user

    # ------------------------------------------------------------------ QP
    def _setup_qp(self) -> None:
        cfg = self.config
        # Variables z = (d, s, sqrt(K) sl, sqrt(K) sr); OSQP minimises 1/2 z'Pz + q'z. Scaling
        # the slacks by sqrt(K_viol) keeps P well conditioned (K_viol is "very high"); the slack
        # columns of A carry 1/sqrt(K_viol) instead, which OSQP's equilibration handles well.
        self._P = sp.csc_matrix(
            np.diag([2 * cfg.weight_throttle, 2 * cfg.weight_steering, 2.0, 2.0])
        )
        # Rows 0-7: psi_lin + slack >= 0 for (now, end of hold) x (left corner 1, left corner 2,
        # right corner 1, right corner 2), ordered now L1 L2 R1 R2, end L1 L2 R1 R2; row 8 the
        # throttle box, 9 the steering box, 10 sl >= 0, 11 sr >= 0. CSC pattern, column major:
        # d: rows 0-8; s: rows 0-7 and 9; sl: rows 0, 1, 4, 5, 10; sr: rows 2, 3, 6, 7, 11.
        indices = np.array(
            [*range(9), *range(8), 9, 0, 1, 4, 5, 10, 2, 3, 6, 7, 11], dtype=np.int64
        )
        indptr = np.array([0, 9, 18, 23, 28], dtype=np.int64)
        self._Ax = np.ones(28)
        self._Ax[18:] = 1.0 / math.sqrt(cfg.K_viol)
        A = sp.csc_matrix((self._Ax.copy(), indices, indptr), shape=(12, 4))
        self._l = np.array([-np.inf] * 8 + [-1.0, -1.0, 0.0, 0.0])
        self._u = np.array([np.inf] * 8 + [1.0, 1.0, np.inf, np.inf])
        self._qp = osqp.OSQP()
        self._qp.setup(
            P=self._P,
            q=np.zeros(4),
            A=A,
            l=self._l.copy(),
            u=self._u.copy(),
            verbose=False,
            warm_starting=True,
            polishing=cfg.polishing,
            eps_abs=cfg.eps_abs,
            eps_rel=cfg.eps_rel,
            max_iter=cfg.max_iter,
        )
        # The solver object behind OSQP's Python interface: its update_data_vec /
        # update_data_mat / solve are what OSQP.update / OSQP.solve call, without the argument
        # copies, derivative cache and result namespace (~30 us a round); None: use those.
        low = getattr(self._qp, "_solver", None)
        if not all(hasattr(low, n) for n in ("update_data_vec", "update_data_mat", "solve")):
            low = None
        self._low = low
        self._lo = self._l.copy()

    def _solve_qp(self, q: np.ndarray | None, lo: np.ndarray, Ax: np.ndarray):
        """Update ``q`` (unless None), ``l`` and ``A``'s values and solve: ``(x, status, us)``."""
        low = self._low
        if low is None:
            if q is None:
                self._qp.update(l=lo, Ax=Ax)
            else:
                self._qp.update(q=q, l=lo, Ax=Ax)
            res = self._qp.solve(raise_error=False)
            return res.x, res.info.status_val, float(res.info.solve_time) * 1e6
        low.update_data_vec(q=q, l=lo, u=None)
        low.update_data_mat(P_x=None, P_i=None, A_x=Ax, A_i=None)
        low.solve()
        info = low.info
        return low.solution.x, info.status_val, float(info.solve_time) * 1e6

    # ------------------------------------------------------------------ barrier
    def _local(self, state: np.ndarray, s_hint: float | None) -> tuple[Local, float]:
        x, y, phi, vx, vy, om = state[:6].tolist()
        hint = s_hint if s_hint is not None else self._s_hint
        fp = self._table.project(x, y, hint)
        self._s_hint = fp.s
        m = self.config.margin
        mu = wrap_angle(phi - fp.heading)
        # The two corners farthest left and the two farthest right at the current heading
        # error: each gets its own barrier (at mu ~ 0 the front and rear corners tie, and only
        # their pair tells which way a yaw moment moves the footprint).
        sm, cm = math.sin(mu), math.cos(mu)
        order = sorted(self._corners, key=lambda c: c[0] * sm + c[1] * cm)
        loc = Local(
            e=fp.e,
            mu=mu,
            vx=vx,
            vy=vy,
            om=om,
            kappa=fp.kappa,
            w_left=fp.w_left - m,
            w_right=fp.w_right - m,
            corners=(order[-1], order[-2], order[0], order[1]),
        )
        return loc, fp.s

    def _psi(self, g: Local, e: float, mu: float, vx: float, vy: float, om: float, acc):
        """``psi`` of the four barrier corners (L1, L2, R1, R2), ``(h_left, h_right)`` (the
        smaller corner value per side), ``e_dot`` and ``mu_dot`` at a Frenet state."""
        ax, ay, aw = acc
        kappa = g.kappa
        sm, cm = math.sin(mu), math.cos(mu)
        v_t = vx * cm - vy * sm  # speed along the centerline tangent
        v_n = vx * sm + vy * cm  # = e_dot
        one_m = max(1.0 - kappa * e, 1e-3)
        mu_dot = om - kappa * v_t / one_m
        # s'' = (cm vx' - sm vy') / one_m + rest (curvature taken constant locally); mu'' below.
        rest = -mu_dot * v_n / one_m + kappa * v_t * v_n / one_m**2
        mu_dd = aw - kappa * ((cm * ax - sm * ay) / one_m + rest)
        base = ax * sm + ay * cm + mu_dot * v_t  # e'' of the reference point
        l12 = self.lambda1 * self.lambda2
        lsum = self.lambda1 + self.lambda2
        md2 = mu_dot * mu_dot
        out = [0.0, 0.0, 0.0, 0.0]
        hl = hr = math.inf
        for k, (a, b) in enumerate(g.corners):
            # Corner lateral offset e_c = e + p(mu): p = a sin mu + b cos mu, p' = dp/dmu.
            p = a * sm + b * cm
            dp = a * cm - b * sm
            ec_d = v_n + dp * mu_dot
            ec_dd = base + dp * mu_dd - p * md2
            if k < 2:  # left wall: h = w_left - e_c
                h = g.w_left - (e + p)
                out[k] = -l12 * ec_dd - lsum * ec_d + h
                hl = min(hl, h)
            else:  # right wall: h = w_right + e_c
                h = g.w_right + (e + p)
                out[k] = l12 * ec_dd + lsum * ec_d + h
                hr = min(hr, h)
        return out, hl, hr, v_n, mu_dot

    def _evaluate(self, g: Local, d: float, s: float) -> list[float]:
        """The 8 ``psi`` rows (now L1 L2 R1 R2, end of hold L1 L2 R1 R2) for command ``(d, s)``.

        Without a hold time the end-of-hold values repeat the current ones.
        """
        delta = s * self._delta_max
        acc0 = self._acc(g.vx, g.vy, g.om, d, delta)
        now, _, _, e_dot, mu_dot = self._psi(g, g.e, g.mu, g.vx, g.vy, g.om, acc0)
        H = self.hold
        if H <= 0.0:
            return now + now
        vx1 = g.vx + H * acc0[0]
        vy1 = g.vy + H * acc0[1]
        om1 = g.om + H * acc0[2]
        acc1 = self._acc(vx1, vy1, om1, d, delta)
        end, *_ = self._psi(g, g.e + H * e_dot, g.mu + H * mu_dot, vx1, vy1, om1, acc1)
        return now + end

    # ------------------------------------------------------------------ rows
    def _rows(self, g: Local, d: float, s: float) -> list[float]:
        """The 8 ``psi`` rows for command ``(d, s)``: :meth:`_evaluate`'s values, fast for the
        built-in model (:class:`~mjrace.control.cbf_rows.BarrierRows`, prepared by
        :meth:`_setup_call`), else :meth:`_evaluate` itself."""
        if not self._analytic:
            return self._evaluate(g, d, s)
        return self._fast.rows_many(d, (s,))[0]

    def _rows_many(self, d: float, steering: tuple[float, ...]) -> list[list[float]]:
        """:meth:`_rows` for throttle ``d`` and each steering value (built-in model)."""
        return self._fast.rows_many(d, steering)

    def _rows_jac(
        self, g: Local, d: float, s: float, steering: bool = True
    ) -> tuple[list[float], list[list[float]]]:
        """:meth:`_rows` and ``d psi / d d`` (and ``d psi / d s`` when ``steering``) at
        ``(d, s)``: ``(psi, [column_d, column_s])``, each column the 8 rows. Built-in model:
        analytic (:meth:`~mjrace.control.cbf_rows.BarrierRows.rows_jac`); otherwise
        :meth:`_evaluate` and :meth:`_gradient`'s finite differences."""
        if not self._analytic:
            psi = self._evaluate(g, d, s)
            G = self._gradient(g, np.array([d, s]), psi, steering)
            return psi, G.T.tolist() if steering else [G[:, 0].tolist()]
        return self._fast.rows_jac(d, s, steering)

    def evaluate(self, state: np.ndarray, u: np.ndarray, s_hint: float | None = None) -> dict:
        """Barrier values and ``psi`` (now and at the end of the hold) of a command at a state."""
        g, s = self._local(np.asarray(state, dtype=float), s_hint)
        u = clip_action(u)
        h_l, h_r = self._setup_call(g)
        psi = self._rows(g, float(u[0]), float(u[1]))
        return {
            "s": s,
            "e": g.e,
            "h_left": h_l,
            "h_right": h_r,
            "psi_left": min(psi[0], psi[1]),
            "psi_right": min(psi[2], psi[3]),
            "psi_left_end": min(psi[4], psi[5]) if self.hold > 0 else math.nan,
            "psi_right_end": min(psi[6], psi[7]) if self.hold > 0 else math.nan,
        }

    def _setup_call(self, g: Local) -> tuple[float, float]:
        """Per-call preparation; returns the closest corners' ``(h_left, h_right)``."""
        if self._analytic:
            self._fast.prepare(g)
            return self._fast.h_now
        _, h_l, h_r, _, _ = self._psi(g, g.e, g.mu, g.vx, g.vy, g.om, (0.0, 0.0, 0.0))
        return h_l, h_r

    def _merit(self, du0: float, du1: float, psi) -> float:
        """The QP objective with the true (nonlinear) ``psi``: used to keep the best iterate."""
        cfg = self.config
        cl = min(psi[0], psi[1], psi[4], psi[5], 0.0)
        cr = min(psi[2], psi[3], psi[6], psi[7], 0.0)
        return (
            cfg.K_viol * (cl * cl + cr * cr)
            + cfg.weight_throttle * du0 * du0
            + cfg.weight_steering * du1 * du1
        )

    # ------------------------------------------------------------------ filter
    def filter(
        self, state: np.ndarray, u_ref: np.ndarray, s_hint: float | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """The safe command closest to ``u_ref`` and a report of what the shield did.

        Args:
            state: ``(x, y, yaw, vx, vy, omega)`` with body-frame velocities.
            u_ref: the agent's command ``[d, steering]`` in ``[-1, 1]`` (clipped first).
            s_hint: centerline arc length near the car (speeds up and disambiguates the
                projection); the shield otherwise keeps its own hint from the last call.

        Returns:
            ``(u, info)``. ``info`` holds ``violation_left``/``violation_right`` (``C`` of eq. 5
            for ``u_ref`` at the current state, worst corner: what the reward penalises),
            ``residual_left``/``residual_right`` (the same for the returned ``u``, the worse of
            now and end of hold), ``interference`` (``|u - u_ref|``, Euclidean in normalised
            units), ``h_left``/``h_right`` (m, closest corner), ``psi_left``/``psi_right`` (for
            ``u_ref``), ``active`` (the command was changed), ``qp_solves``, ``solve_time_us``
            (OSQP's own solve time summed over the rounds) and ``solver_failed``.
        """
        state = np.asarray(state, dtype=float)
        d_ref, s_ref = np.asarray(u_ref, dtype=float).reshape(2).tolist()
        d_ref = min(max(d_ref, -1.0), 1.0)  # clip_action, in Python floats
        s_ref = min(max(s_ref, -1.0), 1.0)
        u_ref = np.array([d_ref, s_ref])
        g, _ = self._local(state, s_hint)
        info: dict[str, Any] = {"active": False, "qp_solves": 0, "solve_time_us": 0.0}
        info["solver_failed"] = False
        info["h_left"], info["h_right"] = self._setup_call(g)
        psi_ref = self._rows(g, d_ref, s_ref)
        if self.lambda1 * self.lambda2 == 0.0 or min(psi_ref) >= -self.config.activation_tol:
            # Safe, or (lambdas 0) psi = h does not depend on u: nothing to filter.
            return self._finish(u_ref, u_ref, psi_ref, psi_ref, info)

        cfg = self.config
        (d_lin, s_lin), psi_lin, merit_lin, G = self._scan(g, d_ref, s_ref, psi_ref)
        (d_out, s_out), psi_out, merit_out = (d_lin, s_lin), psi_lin, merit_lin
        q: np.ndarray | None = np.array(
            [-2 * cfg.weight_throttle * d_ref, -2 * cfg.weight_steering * s_ref, 0.0, 0.0]
        )
        lo, Ax = self._lo, self._Ax
        n_it = cfg.sqp_iterations
        K, wd, ws = cfg.K_viol, cfg.weight_throttle, cfg.weight_steering
        for it in range(n_it):
            gd, gs = G  # d psi / d u at (d_lin, s_lin)
            lo[:8] = [gd[i] * d_lin + gs[i] * s_lin - psi_lin[i] for i in range(8)]
            Ax[0:8] = gd
            Ax[9:17] = gs
            z, status, t_us = self._solve_qp(q, lo, Ax)
            q = None  # q is the same in every round of a call
            info["qp_solves"] += 1
            info["solve_time_us"] += t_us
            if z is None:
                zd = zs = math.nan
            else:
                zd, zs = float(z[0]), float(z[1])
            if not (math.isfinite(zd) and math.isfinite(zs)) or status not in _USABLE_STATUS:
                info["solver_failed"] = True
                self._setup_qp()  # drop a corrupted warm start
                break
            d_new, s_new = min(max(zd, -1.0), 1.0), min(max(zs, -1.0), 1.0)
            done = max(abs(d_new - d_lin), abs(s_new - s_lin)) < cfg.sqp_tol
            if done or it == n_it - 1:
                psi_new = self._rows(g, d_new, s_new)
            else:  # the next round linearises here
                psi_new, G = self._rows_jac(g, d_new, s_new)
            dd, ds = d_new - d_ref, s_new - s_ref
            cl = min(psi_new[0], psi_new[1], psi_new[4], psi_new[5], 0.0)  # _merit, inline
            cr = min(psi_new[2], psi_new[3], psi_new[6], psi_new[7], 0.0)
            merit_new = K * (cl * cl + cr * cr) + wd * dd * dd + ws * ds * ds
            if merit_new < merit_out:
                (d_out, s_out), psi_out, merit_out = (d_new, s_new), psi_new, merit_new
            if done:
                break
            d_lin, s_lin, psi_lin = d_new, s_new, psi_new
        u_out = np.array([d_out, s_out])
        info["active"] = d_out != d_ref or s_out != s_ref
        return self._finish(u_out, u_ref, psi_ref, psi_out, info)

    def _gradient(self, g: Local, u: np.ndarray, psi_u, steering: bool = True) -> np.ndarray:
        """``d psi / d(d, s)`` by one-sided finite differences inside the box, ``(8, 2)``
        (the reference method; the steering column NaN unless ``steering``)."""
        h = self.config.fd_step
        d, s = float(u[0]), float(u[1])
        hd = h if d + h <= 1.0 else -h
        hs = h if s + h <= 1.0 else -h
        p0 = np.asarray(psi_u)
        G = np.full((8, 2), np.nan)
        G[:, 0] = (np.asarray(self._evaluate(g, d + hd, s)) - p0) / hd
        if steering:
            G[:, 1] = (np.asarray(self._evaluate(g, d, s + hs)) - p0) / hs
        return G

    def _scan(
        self, g: Local, d_ref: float, s_ref: float, psi_ref
    ) -> tuple[tuple[float, float], list[float], float, list[list[float]]]:
        """Best command on a steering grid, each with its best throttle: the SQP's start.

        ``psi`` is nearly affine in throttle at fixed steering (the drive force is linear in
        ``d``), so for each steering value of the grid the throttle is chosen among ``d_ref``,
        the box ends and the roots of each row's affine ``psi(d)``, with the throttle slope at
        ``u_ref``. The best grid point under the true objective is returned with its ``psi`` and
        objective value and its ``d psi / d u`` columns.
        """
        cfg = self.config
        K, wd, ws = cfg.K_viol, cfg.weight_throttle, cfg.weight_steering
        # throttle slope of each row at u_ref
        gd = self._rows_jac(g, d_ref, s_ref, steering=False)[1][0]
        g0, g1, g2, g3, g4, g5, g6, g7 = gd
        slopes = [(i, gd[i]) for i in range(8) if abs(gd[i]) > 1e-12]
        best_m, best_u = math.inf, (d_ref, s_ref)
        grid = self._scan_grid
        # s_ref last, unless on the grid: a repeated steering value cannot improve
        steer = grid if s_ref in grid else (*grid, s_ref)
        others = tuple(s_k for s_k in steer if s_k != s_ref)
        if self._analytic:
            rows = iter(self._rows_many(d_ref, others))
        else:
            rows = iter([self._evaluate(g, d_ref, s_k) for s_k in others])
        for s_k in steer:
            pk = psi_ref if s_k == s_ref else next(rows)
            # Candidates in order: d_ref, the box ends, the root of each violated row (a
            # repeated candidate has the same objective and cannot replace the first).
            cands = [d_ref, -1.0, 1.0]
            for i, gi in slopes:
                p = pk[i]
                if p < 0.0:
                    r = d_ref - p / gi
                    cands.append(-1.0 if r < -1.0 else (1.0 if r > 1.0 else r))
            p0, p1, p2, p3, p4, p5, p6, p7 = pk
            m_s = ws * (s_k - s_ref) ** 2
            # The most violated row of each wall at d_ref gives a lower bound of a candidate's
            # objective: the same expression with fewer rows, every operation monotone, so a
            # bound in floating point too. A candidate whose bound is not below the best
            # objective so far cannot replace it and is skipped.
            if p0 <= p1 and p0 <= p4 and p0 <= p5:
                pl, gl = p0, g0
            elif p1 <= p4 and p1 <= p5:
                pl, gl = p1, g1
            elif p4 <= p5:
                pl, gl = p4, g4
            else:
                pl, gl = p5, g5
            if p2 <= p3 and p2 <= p6 and p2 <= p7:
                pr, gr = p2, g2
            elif p3 <= p6 and p3 <= p7:
                pr, gr = p3, g3
            elif p6 <= p7:
                pr, gr = p6, g6
            else:
                pr, gr = p7, g7
            for d in cands:
                dd = d - d_ref
                a = pl + gl * dd
                b = pr + gr * dd
                a2 = a * a if a < 0.0 else 0.0
                b2 = b * b if b < 0.0 else 0.0
                if K * (a2 + b2) + wd * dd * dd + m_s >= best_m:
                    continue
                cl = min(0.0, p0 + g0 * dd, p1 + g1 * dd, p4 + g4 * dd, p5 + g5 * dd)
                cr = min(0.0, p2 + g2 * dd, p3 + g3 * dd, p6 + g6 * dd, p7 + g7 * dd)
                m = K * (cl * cl + cr * cr) + wd * dd * dd + m_s
                if m < best_m:
                    best_m, best_u = m, (d, s_k)
        psi_best, G = self._rows_jac(g, best_u[0], best_u[1])
        merit = self._merit(best_u[0] - d_ref, best_u[1] - s_ref, psi_best)
        return best_u, psi_best, merit, G

    def _finish(self, u, u_ref, psi_ref, psi_out, info) -> tuple[np.ndarray, dict[str, Any]]:
        info["psi_left"] = float(min(psi_ref[0], psi_ref[1]))
        info["psi_right"] = float(min(psi_ref[2], psi_ref[3]))
        info["violation_left"] = max(0.0, -info["psi_left"])
        info["violation_right"] = max(0.0, -info["psi_right"])
        info["residual_left"] = float(
            max(0.0, -min(psi_out[0], psi_out[1], psi_out[4], psi_out[5]))
        )
        info["residual_right"] = float(
            max(0.0, -min(psi_out[2], psi_out[3], psi_out[6], psi_out[7]))
        )
        info["interference"] = math.hypot(float(u[0] - u_ref[0]), float(u[1] - u_ref[1]))
        self.last_info = info
        return np.array(u, dtype=float), info
