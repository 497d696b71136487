"""The CBF shield's rows with the built-in eq. 2 model, fast: the ``psi`` rows of
:class:`~mjrace.control.cbf.CBFShield` for many commands at one state, and their analytic
derivatives in the command.

Everything that does not depend on the command is computed once per filter call
(:meth:`BarrierRows.prepare`): the Frenet rates, each corner's offset and wall distance now
and at the end of the hold, and the current state's share of
:func:`~mjrace.vehicle.dynamics.body_forces` (the rear tire, the resistances and the front slip
angle without the steering). A command then costs one ``body_forces`` and some sixty flops. The
expressions are those of the shield's straightforward evaluation (``CBFShield._psi``) split in
two, the same operations in the same order, so the rows come out with the same bits
(tests/test_cbf.py). The code is unrolled over the four corners on purpose: it runs a dozen
times per filter call, where a function call or a numpy array costs more than the arithmetic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mjrace.vehicle.dynamics import Coeffs, body_forces, body_forces_jvp


@dataclass
class Local:
    """The car in the Frenet frame of the centerline, frozen geometry for one filter call."""

    e: float
    mu: float
    vx: float
    vy: float
    om: float
    kappa: float
    w_left: float  # usable (margin already subtracted)
    w_right: float
    corners: tuple  # body (a, b) of the barrier corners L1, L2, R1, R2


class BarrierRows:
    """The rows of one shield (its hold time and steering limit) for the built-in model.

    Call :meth:`configure` when the curriculum changes the lambdas or the tire, :meth:`prepare`
    once per filter call, then :meth:`rows_many` and :meth:`rows_jac` for the commands."""

    def __init__(self, hold: float, delta_max: float) -> None:
        self.hold = hold
        self.delta_max = delta_max
        self.coeffs: Coeffs = ()
        self.lambda1 = self.lambda2 = 0.0
        #: ``(h_left, h_right)`` of the closest corners at the prepared state
        self.h_now = (math.inf, math.inf)
        self._pf: tuple = ()
        self._f0: tuple | None = None

    def configure(self, coeffs: Coeffs, lambda1: float, lambda2: float) -> None:
        """The tire coefficients (:func:`~mjrace.vehicle.dynamics.model_coeffs`) and lambdas."""
        self.coeffs, self.lambda1, self.lambda2 = coeffs, lambda1, lambda2

    def prepare(self, g: Local) -> None:
        """Everything the rows need that does not depend on the command, once per call.

        The expressions are those of :meth:`CBFShield._psi <mjrace.control.cbf.CBFShield._psi>` (the same operations, so the rows come out
        with the same bits), split into the command-free part computed here and the part that
        depends on the accelerations (:meth:`rows_many`). At the end of the hold ``e`` and ``mu``
        follow from the current rates only, so their sines, cosines and the corner offsets are
        also per call.
        """
        kappa = g.kappa
        l12 = self.lambda1 * self.lambda2
        lsum = self.lambda1 + self.lambda2
        H = self.hold
        # now
        mu = g.mu
        sm, cm = math.sin(mu), math.cos(mu)
        v_t = g.vx * cm - g.vy * sm
        v_n = g.vx * sm + g.vy * cm
        one_m = max(1.0 - kappa * g.e, 1e-3)
        mu_dot = g.om - kappa * v_t / one_m
        rest = -mu_dot * v_n / one_m + kappa * v_t * v_n / one_m**2
        md2 = mu_dot * mu_dot
        now = []  # per corner: dp, p mu'^2, lsum e_c', h
        for k, (a, b) in enumerate(g.corners):
            p = a * sm + b * cm
            dp = a * cm - b * sm
            ec_d = v_n + dp * mu_dot
            h = g.w_left - (g.e + p) if k < 2 else g.w_right + (g.e + p)
            now.append((dp, p * md2, lsum * ec_d, h))
        self.h_now = (min(now[0][3], now[1][3]), min(now[2][3], now[3][3]))
        # end of the hold: e and mu of the Euler step
        e1 = g.e + H * v_n
        mu1 = mu + H * mu_dot
        sm1, cm1 = math.sin(mu1), math.cos(mu1)
        one1 = max(1.0 - kappa * e1, 1e-3)
        end = []  # per corner: p, dp, h
        for k, (a, b) in enumerate(g.corners):
            p = a * sm1 + b * cm1
            dp = a * cm1 - b * sm1
            h = g.w_left - (e1 + p) if k < 2 else g.w_right + (e1 + p)
            end.append((p, dp, h))
        c = self.coeffs
        self._pf = (
            c, c[0], c[1], self.delta_max, g.vx, g.vy, g.om, kappa, l12, lsum, H,
            sm, cm, one_m, rest, mu_dot * v_t, *now[0], *now[1], *now[2], *now[3],
            sm1, cm1, one1, *end[0], *end[1], *end[2], *end[3],
        )  # fmt: skip
        # The current state's share of body_forces (the rear tire, resistances, front slip
        # angle without steering): the same operations, in the dynamic range only.
        (_, _, lf, lr, bf, cf, df, br, cr, dr, cm1, cm2, croll, cd, vkin, _, _, _, vroll,
         vlim, vl0, vlinv) = c  # fmt: skip
        vx, vy, om = g.vx, g.vy, g.om
        speed = abs(vx)
        if speed >= vkin:
            fry = dr * math.sin(cr * math.atan(br * math.atan((om * lr - vy) / speed)))
            self._f0 = (
                cm1 - cm2 * vx,  # drive per unit throttle
                vx if speed > vl0 else 0.0,  # limiter acts when d * this > 0
                max(0.0, (vlim - speed) * vlinv),
                croll * math.tanh(vx / vroll),
                cd * vx * abs(vx),
                vx >= 0.0,
                math.atan((om * lf + vy) / speed),
                fry, fry * lr, lf, bf, cf, df,
            )  # fmt: skip
        else:
            self._f0 = None

    def rows_many(self, d: float, steering: tuple[float, ...]) -> list[list[float]]:
        """The 8 ``psi`` rows (now L1 L2 R1 R2, end of the hold L1 L2 R1 R2) for throttle ``d`` and
        each steering value, from :meth:`prepare`'s per-call part."""
        (c, m, iz, dmax, vx, vy, om, kappa, l12, lsum, H, sm, cm, one_m, rest, mdvt,
         q0, r0, t0, h0, q1, r1, t1, h1, q2, r2, t2, h2, q3, r3, t3, h3,
         sm1, cm1, one1, P0, Q0, H0, P1, Q1, H1, P2, Q2, H2, P3, Q3, H3) = self._pf  # fmt: skip
        # Unrolled over the corners (L1 L2 R1 R2): per corner q = p'(mu), r = p mu'^2,
        # t = lsum e_c', h; at the end of the hold P = p, Q = p', H = h.
        f0 = self._f0
        if f0 is not None:  # the current state's drive force does not depend on steering
            cmv, lim_vx, limf, roll, drag, fwd, atq, fry, frylr, lf, bf, cf, df = f0
            drive = cmv * d
            if d * lim_vx > 0.0:
                drive *= limf
            frx = drive - roll - drag
        sin, cos, atan = math.sin, math.cos, math.atan
        out = []
        for s in steering:
            delta = s * dmax
            if f0 is None:
                fx, fy, mz = body_forces(c, vx, vy, om, d, delta)
            else:  # body_forces at the current state, its prepared share
                ffy = df * sin(cf * atan(bf * ((delta if fwd else -delta) - atq)))
                cosd = cos(delta)
                fx, fy, mz = frx - ffy * sin(delta), fry + ffy * cosd, ffy * lf * cosd - frylr
            ax, ay, aw = fx / m + vy * om, fy / m - vx * om, mz / iz
            mu_dd = aw - kappa * ((cm * ax - sm * ay) / one_m + rest)
            base = ax * sm + ay * cm + mdvt
            n0 = -l12 * (base + q0 * mu_dd - r0) - t0 + h0
            n1 = -l12 * (base + q1 * mu_dd - r1) - t1 + h1
            n2 = l12 * (base + q2 * mu_dd - r2) + t2 + h2
            n3 = l12 * (base + q3 * mu_dd - r3) + t3 + h3
            if H <= 0.0:
                out.append([n0, n1, n2, n3, n0, n1, n2, n3])
                continue
            vx1, vy1, om1 = vx + H * ax, vy + H * ay, om + H * aw
            fx, fy, mz = body_forces(c, vx1, vy1, om1, d, delta)
            ax, ay, aw = fx / m + vy1 * om1, fy / m - vx1 * om1, mz / iz
            v_t = vx1 * cm1 - vy1 * sm1
            v_n = vx1 * sm1 + vy1 * cm1
            mu_dot = om1 - kappa * v_t / one1
            rest1 = -mu_dot * v_n / one1 + kappa * v_t * v_n / one1**2
            mu_dd = aw - kappa * ((cm1 * ax - sm1 * ay) / one1 + rest1)
            base = ax * sm1 + ay * cm1 + mu_dot * v_t
            md2 = mu_dot * mu_dot
            out.append([
                n0, n1, n2, n3,
                -l12 * (base + Q0 * mu_dd - P0 * md2) - lsum * (v_n + Q0 * mu_dot) + H0,
                -l12 * (base + Q1 * mu_dd - P1 * md2) - lsum * (v_n + Q1 * mu_dot) + H1,
                l12 * (base + Q2 * mu_dd - P2 * md2) + lsum * (v_n + Q2 * mu_dot) + H2,
                l12 * (base + Q3 * mu_dd - P3 * md2) + lsum * (v_n + Q3 * mu_dot) + H3,
            ])  # fmt: skip
        return out

    def rows_jac(self, d: float, s: float, steering: bool = True) -> tuple[list[float], list[list[float]]]:
        """The rows and ``d psi / d d`` (and ``d psi / d s`` when ``steering``) at ``(d, s)``:
        ``(psi, [column_d, column_s])``, each column the 8 rows. Analytic, forward mode in the
        command directions through :func:`~mjrace.vehicle.dynamics.body_forces_jvp`, the Euler
        step of the hold and the Frenet kinematics (``psi`` with the same bits as
        :meth:`rows_many`)."""
        (c, m, iz, dm, vx, vy, om, kappa, l12, lsum, H, sm, cm, one_m, rest, mdvt,
         q0, r0, t0, h0, q1, r1, t1, h1, q2, r2, t2, h2, q3, r3, t3, h3,
         sm1, cm1, one1, P0, Q0, H0, P1, Q1, H1, P2, Q2, H2, P3, Q3, H3) = self._pf  # fmt: skip
        delta = s * dm
        dirs = ((0.0, 0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 0.0, dm))
        f0 = self._f0
        if f0 is None:
            (fx, fy, mz), tf = body_forces_jvp(
                c, vx, vy, om, d, delta, dirs if steering else dirs[:1]
            )
        else:  # the prepared share and its derivatives in d and delta (body_forces_jvp's, specialised)
            cmv, lim_vx, limf, roll, drag, fwd, atq, fry, frylr, lf, bf, cf, df = f0
            drive = cmv * d
            drive_d = cmv
            if (d if d != 0.0 else 1.0) * lim_vx > 0.0:
                drive *= limf
                drive_d = cmv * limf
            xf = bf * ((delta if fwd else -delta) - atq)
            inf_ = cf * math.atan(xf)
            ffy = df * math.sin(inf_)
            sdl, cosd = math.sin(delta), math.cos(delta)
            frx = drive - roll - drag
            fx, fy, mz = frx - ffy * sdl, fry + ffy * cosd, ffy * lf * cosd - frylr
            tf = [(drive_d, 0.0, 0.0)]
            if steering:
                t_ffy = df * math.cos(inf_) * cf * bf / (1.0 + xf * xf) * (dm if fwd else -dm)
                t_fy = cosd * t_ffy - ffy * sdl * dm
                tf.append((-sdl * t_ffy - ffy * cosd * dm, t_fy, lf * t_fy))
        ax, ay, aw = fx / m + vy * om, fy / m - vx * om, mz / iz
        mu_dd = aw - kappa * ((cm * ax - sm * ay) / one_m + rest)
        base = ax * sm + ay * cm + mdvt
        psi = [
            -l12 * (base + q0 * mu_dd - r0) - t0 + h0,
            -l12 * (base + q1 * mu_dd - r1) - t1 + h1,
            l12 * (base + q2 * mu_dd - r2) + t2 + h2,
            l12 * (base + q3 * mu_dd - r3) + t3 + h3,
        ]
        # tangents of (vx', vy', omega') now, per command direction (throttle, steering)
        ta0 = [(tfx / m, tfy / m, tmz / iz) for tfx, tfy, tmz in tf]
        cols: list[list[float]] = []
        for tax, tay, taw in ta0:
            tmu_dd = taw - kappa * (cm * tax - sm * tay) / one_m
            tbase = tax * sm + tay * cm
            cols.append([
                -l12 * (tbase + q0 * tmu_dd), -l12 * (tbase + q1 * tmu_dd),
                l12 * (tbase + q2 * tmu_dd), l12 * (tbase + q3 * tmu_dd),
            ])  # fmt: skip
        if H <= 0.0:
            return psi + psi, [col + col for col in cols]
        vx1, vy1, om1 = vx + H * ax, vy + H * ay, om + H * aw
        # tangents of the end-of-hold velocities and the command, per direction
        t1 = [
            (H * tax, H * tay, H * taw, d0[3], d0[4]) for (tax, tay, taw), d0 in zip(ta0, dirs)
        ]
        (fx, fy, mz), tf = body_forces_jvp(c, vx1, vy1, om1, d, delta, t1)
        ax, ay, aw = fx / m + vy1 * om1, fy / m - vx1 * om1, mz / iz
        v_t = vx1 * cm1 - vy1 * sm1
        v_n = vx1 * sm1 + vy1 * cm1
        mu_dot = om1 - kappa * v_t / one1
        rest1 = -mu_dot * v_n / one1 + kappa * v_t * v_n / one1**2
        mu_dd = aw - kappa * ((cm1 * ax - sm1 * ay) / one1 + rest1)
        base = ax * sm1 + ay * cm1 + mu_dot * v_t
        md2 = mu_dot * mu_dot
        psi += [
            -l12 * (base + Q0 * mu_dd - P0 * md2) - lsum * (v_n + Q0 * mu_dot) + H0,
            -l12 * (base + Q1 * mu_dd - P1 * md2) - lsum * (v_n + Q1 * mu_dot) + H1,
            l12 * (base + Q2 * mu_dd - P2 * md2) + lsum * (v_n + Q2 * mu_dot) + H2,
            l12 * (base + Q3 * mu_dd - P3 * md2) + lsum * (v_n + Q3 * mu_dot) + H3,
        ]  # fmt: skip
        kn = kappa / one1
        kn2 = kappa / one1**2
        for (tvx, tvy, tom, _, _), (tfx, tfy, tmz), col in zip(t1, tf, cols):
            tax1 = tfx / m
            tay1 = tfy / m
            taw1 = tmz / iz
            tax1 += tvy * om1 + vy1 * tom
            tay1 -= tvx * om1 + vx1 * tom
            tv_t = tvx * cm1 - tvy * sm1
            tv_n = tvx * sm1 + tvy * cm1
            tmu_dot = tom - kn * tv_t
            trest = -(tmu_dot * v_n + mu_dot * tv_n) / one1 + kn2 * (tv_t * v_n + v_t * tv_n)
            tmu_dd = taw1 - kappa * ((cm1 * tax1 - sm1 * tay1) / one1 + trest)
            tbase = tax1 * sm1 + tay1 * cm1 + tmu_dot * v_t + mu_dot * tv_t
            tmd2 = 2.0 * mu_dot * tmu_dot
            col += [
                -lsum * (tv_n + Q0 * tmu_dot) - l12 * (tbase + Q0 * tmu_dd - P0 * tmd2),
                -lsum * (tv_n + Q1 * tmu_dot) - l12 * (tbase + Q1 * tmu_dd - P1 * tmd2),
                lsum * (tv_n + Q2 * tmu_dot) + l12 * (tbase + Q2 * tmu_dd - P2 * tmd2),
                lsum * (tv_n + Q3 * tmu_dot) + l12 * (tbase + Q3 * tmu_dd - P3 * tmd2),
            ]
        return psi, cols
