"""Minimum-curvature racing line as a sequence of sparse QPs (after Heilmeier et al. 2020).

The centerline is resampled at a uniform step into points ``r_i`` with left normals ``n_i``
(``i = 0..N-1``, periodic). The racing line is ``p_i = r_i + alpha_i n_i``; the unknowns are the
lateral offsets ``alpha`` (``> 0`` left), bounded by the corridor

    -w_right(s_i) + w/2 <= alpha_i <= w_left(s_i) - w/2

where ``w`` is the width kept clear (car width plus margin). These bounds hold at the samples
only; the line between them is checked afterwards and the bounds tightened where it comes
closer than ``w/2`` to a boundary (:mod:`mjrace.raceline.clearance`). With the periodic central
differences ``p'_i = (p_{i+1} - p_{i-1}) / 2`` and ``p''_i = p_{i+1} - 2 p_i + p_{i-1}`` (the
parameter is the sample index, so no arc-length assumption is made) the curvature of the line is

    kappa_i(alpha) = (x'_i y''_i - y'_i x''_i) / (x'_i^2 + y'_i^2)^(3/2).

Heilmeier's QP linearises ``kappa`` around the centerline by freezing the first derivatives.
We linearise fully (Gauss-Newton): ``kappa(alpha) ~ kappa(alpha_k) + J_k (alpha - alpha_k)``
with the exact, tri-diagonal (periodic) Jacobian ``J_k``, and solve

    min_alpha  |kappa_k + J_k (alpha - alpha_k)|_W^2 / c_k + rho |alpha|^2
               + eps |segments(alpha)|^2 / c_l
    s.t.       corridor bounds,  |alpha - alpha_k| <= trust region

then re-linearise at the new line until the gap between the linearised and the true curvature
of the new line (the *curvature error*) is small. ``c_k`` and ``c_l`` normalise the two terms.
``W = diag(|p'_i| / h)`` weights each sample by the length of line it stands for, so the
objective approximates the integral of ``kappa^2`` along the racing line rather than a sum over
samples (which would favour the outside of hairpins, where the samples along the normals spread
out). The weight depends on ``alpha`` too, so the residual linearised is the weighted curvature
``kappa_i |p'_i|^(1/2) / h^(1/2)`` as a whole; freezing ``W`` at each iterate instead converges to
a line that is not a minimum of the weighted sum (up to 18 % above it on the real tracks).
The iteration stops when the linearisation gap is small *and* the objective has settled, or the
offsets no longer move.
``eps = 0`` is the minimum-curvature line; ``eps > 0`` adds the (exactly quadratic) sum of
squared segment lengths, the shortest-path term of Braghin et al. 2008, used by the minimum-time
refinement. All matrices are sparse and banded; OSQP (through qpsolvers) solves each QP in
milliseconds for a few thousand points.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from qpsolvers import solve_qp

from mjrace.errors import RacelineError
from mjrace.raceline.config import RacelineConfig
from mjrace.tracks.track import Track


@dataclass
class Corridor:
    """The resampled centerline and the bounds of the offsets.

    Attributes:
        s: ``(N,)`` centerline arc lengths of the samples (uniform step).
        step: the step (m).
        ref: ``(N, 2)`` centerline points.
        normal: ``(N, 2)`` left unit normals.
        lb: ``(N,)`` lower bound of the offset (right side, negative).
        ub: ``(N,)`` upper bound of the offset (left side).
        width: the width kept clear (m).
    """

    s: np.ndarray
    step: float
    ref: np.ndarray
    normal: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    width: float

    def points(self, alpha: np.ndarray) -> np.ndarray:
        """Racing-line points ``r + alpha n``."""
        return self.ref + alpha[:, None] * self.normal


@dataclass
class SolveResult:
    """Offsets and diagnostics of one (iterated) solve.

    Attributes:
        alpha: ``(N,)`` offsets.
        iterations: QP solves done.
        curvature_error: last gap between linearised and true curvature (1/m).
        solve_time_s: wall time of the solves.
    """

    alpha: np.ndarray
    iterations: int
    curvature_error: float
    solve_time_s: float


def auto_step(track: Track, config: RacelineConfig) -> float:
    """The resampling step: ``config.step_m`` or ``length / target_points`` clamped."""
    if config.step_m is not None:
        if not config.step_m > 0:
            raise RacelineError(f"step_m must be positive, got {config.step_m}")
        return float(config.step_m)
    return float(np.clip(track.length / config.target_points, config.min_step_m, config.max_step_m))


def build_corridor(track: Track, width: float, config: RacelineConfig) -> Corridor:
    """Resample the centerline and bound the offsets; fail where the track is too narrow."""
    if not (np.isfinite(width) and width >= 0):
        raise RacelineError(f"width to keep clear must be >= 0, got {width}")
    step = auto_step(track, config)
    n = max(8, int(round(track.length / step)))
    s = np.linspace(0.0, track.length, n, endpoint=False)
    half = 0.5 * width + config.boundary_tolerance_m
    lb = -track.width_right(s) + half
    ub = track.width_left(s) - half
    bad = lb > ub
    if np.any(bad):
        i = int(np.argmin(ub - lb))
        total = track.width_left(s[i]) + track.width_right(s[i])
        n_bad = int(bad.sum())
        raise RacelineError(
            f"track {track.name!r} is narrower than the width to keep clear ({width:.3g} m) at "
            f"{n_bad} of {n} places, narrowest at s = {s[i]:.1f} m (track width {total:.3g} m)"
        )
    return Corridor(s, track.length / n, track.xy(s), track.normal(s), lb, ub, float(width))


def _derivs(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    nxt = np.roll(p, -1, axis=0)
    prv = np.roll(p, 1, axis=0)
    return 0.5 * (nxt - prv), nxt - 2.0 * p + prv


def discrete_curvature(p: np.ndarray) -> np.ndarray:
    """Curvature of a closed polyline by periodic central differences (sample-index parameter)."""
    d1, d2 = _derivs(p)
    num = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    return num / np.maximum(np.sum(d1 * d1, axis=1), 1e-300) ** 1.5


def curvature_jacobian(
    p: np.ndarray, normal: np.ndarray, weight_power: float = 0.0
) -> tuple[np.ndarray, sp.csc_matrix]:
    """Curvature of the closed polyline ``p`` and its Jacobian w.r.t. offsets along ``normal``.

    With ``weight_power = m > 0`` the residual is the weighted curvature
    ``kappa_i |p'_i|^m`` instead (its Jacobian includes the derivative of the weight), so that
    ``sum r_i^2`` with ``m = 1/2`` is ``sum kappa_i^2 |p'_i|``, the arc-length integral.

    Row ``i`` depends on ``alpha_{i-1}, alpha_i, alpha_{i+1}`` only (periodic tri-diagonal).
    """
    n = len(p)
    d1, d2 = _derivs(p)
    xp, yp = d1[:, 0], d1[:, 1]
    xpp, ypp = d2[:, 0], d2[:, 1]
    q = np.maximum(xp * xp + yp * yp, 1e-300)
    den = q**1.5
    kappa = (xp * ypp - yp * xpp) / den
    rows, cols, vals = [], [], []
    i = np.arange(n)
    for k, c1, c2 in ((-1, -0.5, 1.0), (0, 0.0, -2.0), (1, 0.5, 1.0)):
        j = (i + k) % n
        nx, ny = normal[j, 0], normal[j, 1]
        dxp, dyp = c1 * nx, c1 * ny
        dxpp, dypp = c2 * nx, c2 * ny
        dnum = dxp * ypp + xp * dypp - dyp * xpp - yp * dxpp
        dq = 2.0 * (xp * dxp + yp * dyp)
        rows.append(i)
        cols.append(j)
        dk = dnum / den - 1.5 * kappa * dq / q
        if weight_power:
            # r = kappa q^(m/2): dr = q^(m/2) (dkappa + kappa (m/2) dq / q)
            dk = q ** (0.5 * weight_power) * (dk + 0.5 * weight_power * kappa * dq / q)
        vals.append(dk)
    if weight_power:
        kappa = kappa * q ** (0.5 * weight_power)
    jac = sp.csc_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    )
    return kappa, jac


def _segment_operator(corr: Corridor) -> tuple[sp.csc_matrix, np.ndarray]:
    """Linear map ``alpha -> segment vectors`` (2N): ``seg = L alpha + l0``."""
    n = len(corr.s)
    i = np.arange(n)
    j = (i + 1) % n
    nx, ny = corr.normal[:, 0], corr.normal[:, 1]
    rows = np.concatenate([i, i, i + n, i + n])
    cols = np.concatenate([j, i, j, i])
    vals = np.concatenate([nx[j], -nx[i], ny[j], -ny[i]])
    lmat = sp.csc_matrix((vals, (rows, cols)), shape=(2 * n, n))
    d = np.roll(corr.ref, -1, axis=0) - corr.ref
    return lmat, np.concatenate([d[:, 0], d[:, 1]])


def polish_box_qp(
    pmat: sp.spmatrix,
    qvec: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    x0: np.ndarray,
    max_iter: int,
    rel_decrease_tol: float = 1e-12,
) -> np.ndarray:
    """Refine ``x0`` towards the exact minimiser of ``1/2 x^T P x + q^T x`` on ``lb <= x <= ub``
    with Bertsekas' (1982) projected Newton method.

    OSQP (first-order ADMM) gets close quickly but converges very slowly on the curvature
    Hessian, whose smooth modes have eigenvalues ~ N^-4 relative to the rough ones: exactly the
    long sweeps across straights that set up the next corner. Each projected Newton step solves
    the banded system on the variables not held at a bound (a sparse direct solve) and backtracks
    along the projected arc, so the objective decreases monotonically; it stops when the relative
    decrease falls below ``rel_decrease_tol`` or after ``max_iter`` steps.
    """
    pm = sp.csr_matrix(pmat)
    x = np.clip(x0, lb, ub)

    def f(z: np.ndarray) -> float:
        return float(0.5 * z @ (pm @ z) + qvec @ z)

    fx = f(x)
    for _ in range(max_iter):
        g = pm @ x + qvec
        pgn = float(np.max(np.abs(x - np.clip(x - g, lb, ub))))
        if pgn == 0.0:
            break
        eps_b = min(1e-3, pgn)
        bind = ((x <= lb + eps_b) & (g > 0)) | ((x >= ub - eps_b) & (g < 0))
        idx = np.flatnonzero(~bind)
        d = np.zeros_like(x)
        if len(idx):
            d[idx] = -spla.spsolve(pm[idx][:, idx].tocsc(), g[idx])
        if not np.all(np.isfinite(d)):
            break
        step, xn, fn = 1.0, x, fx
        for _ in range(30):
            xn = np.clip(x + step * d, lb, ub)
            fn = f(xn)
            if fn <= fx + 1e-4 * float(g @ (xn - x)):
                break
            step *= 0.5
        if fn >= fx:
            break
        done = fx - fn <= rel_decrease_tol * max(abs(fx), 1e-300)
        x, fx = xn, fn
        if done:
            break
    return x


class MinCurvatureSolver:
    """Iterated sparse QP for the offsets on one corridor (reusable for several weights)."""

    def __init__(self, corridor: Corridor, config: RacelineConfig) -> None:
        self.corr = corridor
        self.cfg = config
        self.n = len(corridor.s)
        self._lmat, self._l0 = _segment_operator(corridor)
        self._ltl = (self._lmat.T @ self._lmat).tocsc()
        self._ltl0 = self._lmat.T @ self._l0
        self._c_l = float(np.mean(self._ltl.diagonal()))
        corridor_w = corridor.ub - corridor.lb
        tr = config.trust_region_m
        self.trust = float(0.25 * np.mean(corridor_w + corridor.width) if tr is None else tr)
        if not self.trust > 0:
            raise RacelineError(f"trust_region_m must be positive, got {tr}")
        _, jac0 = curvature_jacobian(corridor.ref, corridor.normal)
        self._c_k = float(np.mean(jac0.multiply(jac0).sum(axis=0)))

    def _residual(self, p: np.ndarray) -> np.ndarray:
        """The residual that :meth:`_model` linearises, at the polyline ``p``."""
        if self.cfg.arc_length_weighting and self.cfg.exact_weight_jacobian:
            return self._weighted_curvature(p)
        return discrete_curvature(p)

    def _weighted_curvature(self, p: np.ndarray) -> np.ndarray:
        """``kappa_i sqrt(|p'_i| / h)`` (plain ``kappa`` without arc-length weighting): the sum
        of its squares is the curvature term of the objective."""
        kappa = discrete_curvature(p)
        if not self.cfg.arc_length_weighting:
            return kappa
        d1 = 0.5 * (np.roll(p, -1, axis=0) - np.roll(p, 1, axis=0))
        return kappa * np.sqrt(np.linalg.norm(d1, axis=1) / self.corr.step)

    def _objective(self, alpha: np.ndarray, length_weight: float) -> float:
        """The QP's objective at ``alpha``, with the true curvature (not the linearised)."""
        r = self._weighted_curvature(self.corr.points(alpha))
        f = float(r @ r) / self._c_k + self.cfg.regularisation * float(alpha @ alpha)
        if length_weight > 0:
            seg = self._lmat @ alpha + self._l0
            f += length_weight / self._c_l * float(seg @ seg)
        return f

    def _model(self, p: np.ndarray) -> tuple[np.ndarray, sp.csc_matrix, sp.csc_matrix]:
        """Residual ``r``, its Jacobian ``J`` and the left factor ``J_w`` of the Hessian
        ``J_w^T J`` at the polyline ``p``."""
        corr, cfg = self.corr, self.cfg
        if cfg.arc_length_weighting and cfg.exact_weight_jacobian:
            r, jac = curvature_jacobian(p, corr.normal, 0.5)
            f = 1.0 / np.sqrt(corr.step)
            return r * f, jac * f, jac * f
        kappa, jac = curvature_jacobian(p, corr.normal)
        if cfg.arc_length_weighting:
            # sum kappa_i^2 ds_i / h approximates the integral of kappa^2 over the line's
            # own arc length; unweighted, points bunching on the inside of a hairpin would
            # count more and push the line to the outside.
            d1 = 0.5 * (np.roll(p, -1, axis=0) - np.roll(p, 1, axis=0))
            wts = np.linalg.norm(d1, axis=1) / corr.step
            return kappa, jac, sp.diags(wts) @ jac
        return kappa, jac, jac

    def solve(self, length_weight: float = 0.0, alpha0: np.ndarray | None = None) -> SolveResult:
        """Iterate QPs from ``alpha0`` (default: the centerline) until convergence.

        Raises:
            RacelineError: the QP has no solution, or the iteration does not converge (names the
                place along the track where the curvature error is largest).
        """
        corr, cfg = self.corr, self.cfg
        t0 = time.perf_counter()
        alpha = np.zeros(self.n) if alpha0 is None else np.clip(alpha0, corr.lb, corr.ub)
        reg = cfg.regularisation * sp.identity(self.n, format="csc")
        err = np.inf
        err_vec = np.zeros(self.n)
        f_old = self._objective(alpha, length_weight)
        it = 0
        for it in range(1, cfg.max_iterations + 1):
            p = corr.points(alpha)
            kappa, jac, jw = self._model(p)
            c = kappa - jac @ alpha
            pmat = (jw.T @ jac) / self._c_k + reg
            qvec = (jw.T @ c) / self._c_k
            if length_weight > 0:
                pmat = pmat + (length_weight / self._c_l) * self._ltl
                qvec = qvec + (length_weight / self._c_l) * self._ltl0
            lb = np.maximum(corr.lb, alpha - self.trust)
            ub = np.minimum(corr.ub, alpha + self.trust)
            x = solve_qp(
                sp.csc_matrix(2.0 * pmat),
                2.0 * qvec,
                lb=lb,
                ub=ub,
                initvals=alpha,
                solver="osqp",
                eps_abs=cfg.osqp_eps_abs,
                eps_rel=cfg.osqp_eps_rel,
                max_iter=cfg.osqp_max_iter,
                polishing=False,
                verbose=False,
            )
            if x is None or not np.all(np.isfinite(x)):
                i = int(np.argmin(corr.ub - corr.lb))
                raise RacelineError(
                    f"racing-line QP did not converge at iteration {it} (OSQP found no solution); "
                    f"tightest corridor at s = {corr.s[i]:.1f} m "
                    f"({corr.ub[i] - corr.lb[i]:.3g} m of room)"
                )
            if cfg.active_set_polish:
                x = polish_box_qp(pmat, qvec, lb, ub, x, cfg.polish_max_iter)
            x = np.clip(x, corr.lb, corr.ub)
            k_true = self._residual(corr.points(x))
            err_vec = np.abs(k_true - (c + jac @ x))
            k_scale = max(float(np.max(np.abs(k_true))), 1e-12)
            err = float(np.max(err_vec))
            step = float(np.max(np.abs(x - alpha)))
            alpha = x
            f_new = self._objective(x, length_weight)
            settled = abs(f_old - f_new) <= cfg.objective_rtol * max(abs(f_new), 1e-300)
            f_old = f_new
            if (err <= cfg.curvature_tol * k_scale and settled) or step <= cfg.offset_tol_m:
                break
        else:
            k_scale = max(float(np.max(np.abs(discrete_curvature(corr.points(alpha))))), 1e-12)
            if err > cfg.fail_curvature_tol * k_scale:
                i = int(np.argmax(err_vec))
                raise RacelineError(
                    f"racing-line iteration did not converge in {cfg.max_iterations} QP solves: "
                    f"curvature error {err:.3g} 1/m (largest at s = {corr.s[i]:.1f} m)"
                )
        return SolveResult(alpha, it, err, time.perf_counter() - t0)
