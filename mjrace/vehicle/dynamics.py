"""The dynamic bicycle model of paper eq. 2 as a numpy/`math` ODE, with a low-speed blend.

State ``(x, y, phi, vx, vy, omega)``: position and yaw in the world frame, velocities in the
body frame. Input ``(d, delta)``: throttle in [-1, 1] and steering angle in **radians**.

High speed (``|vx| >= v_kin``): eq. 2 exactly, with
``F_rx = g (C_m1 - C_m2 vx) d - C_roll sgn(vx) - C_d vx |vx|`` (drag and rolling resistance act
against the motion so that a coasting car stops instead of reversing; ``sgn`` is smoothed over
``ROLL_SMOOTHING_FRACTION * v_kin_min``). ``g`` is the drivetrain's speed limiter
(``CarParams.v_limit``): 1 unless the throttle pushes in the direction of travel within
``v_limit_band`` of ``v_limit``, where it falls linearly to 0 (``g = 1`` always when
``v_limit = 0``, eq. 2 as printed). Reversing uses ``|vx|`` in the slip angles and
``sgn(vx) delta``, so that the tire forces oppose the lateral slip in both directions.

Low speed (``|vx| <= v_kin_min``): the kinematic bicycle, written as accelerations so that a
force-driven body can follow it: ``vx' = F_rx / m``; ``vy`` and ``omega`` follow their kinematic
values ``vx l_r tan(delta) / L`` and ``vx tan(delta) / L`` (derivative of the relation plus a
relaxation with time constant ``tau_kin`` that absorbs steering steps). Between the two speeds a
smoothstep blends the body forces. No division by ``vx`` happens below ``v_kin_min``, so
standstill, stopping and reversing are free of NaN and force spikes.

Everything reduces to :func:`body_forces`, a scalar pure-`math` function over a coefficient
tuple (:func:`model_coeffs`), shared with the MuJoCo tire callback so that both integrate the
very same forces. The applied body forces ``(F_x, F_y, M_z)`` relate to the state derivative by
``vx' = F_x / m + vy omega``, ``vy' = F_y / m - vx omega``, ``omega' = M_z / I_z``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike

from mjrace.vehicle.params import CarParams
from mjrace.vehicle.tire import curriculum_tire

#: Rolling resistance switches sign smoothly (tanh) over this fraction of ``v_kin_min``.
ROLL_SMOOTHING_FRACTION = 0.1

#: Coefficient tuple layout used by :func:`body_forces` (see :func:`model_coeffs`).
COEFF_NAMES = (
    "m", "I_z", "l_f", "l_r", "B_f", "C_f", "D_f", "B_r", "C_r", "D_r",
    "C_m1", "C_m2", "C_roll", "C_d", "v_kin", "v_kin_min", "tau_kin", "wheelbase", "v_roll",
    "v_limit", "v_limit_start", "v_limit_inv_band",
)  # fmt: skip

Coeffs = tuple[float, ...]

# module-level names for the math functions: :func:`body_forces` runs in the physics callback
# (twice per physics step for two cars), where a global name is cheaper than ``math.<name>``
_atan, _sin, _cos, _tan, _tanh = math.atan, math.sin, math.cos, math.tan, math.tanh


@lru_cache(maxsize=512)
def model_coeffs(params: CarParams, t_s: float = 1.0) -> Coeffs:
    """The float tuple :func:`body_forces` consumes, with the eq. 4 tire at ``t_s``."""
    bf, cf, df = curriculum_tire(params.B_f, params.C_f, params.D_f, t_s)
    br, cr, dr = curriculum_tire(params.B_r, params.C_r, params.D_r, t_s)
    p = params
    return (
        p.m, p.I_z, p.l_f, p.l_r, bf, cf, df, br, cr, dr,
        p.C_m1, p.C_m2, p.C_roll, p.C_d, p.v_kin, p.v_kin_min, p.tau_kin,
        p.l_f + p.l_r, max(ROLL_SMOOTHING_FRACTION * p.v_kin_min, 1e-9),
        p.v_limit, (p.v_limit - p.v_limit_band) if p.v_limit > 0 else math.inf, 1.0 / p.v_limit_band,
    )  # fmt: skip


def body_forces(
    c: Coeffs, vx: float, vy: float, w: float, d: float, delta: float
) -> tuple[float, float, float]:
    """Applied body-frame force ``(F_x, F_y)`` (N) and yaw moment ``M_z`` (N m); scalar `math`."""
    (m, iz, lf, lr, bf, cf, df, br, cr, dr, cm1, cm2, croll, cd, vkin, vkmin, tau, L, vroll,
     vlim, vl0, vlinv) = c  # fmt: skip
    speed = abs(vx)
    drive = (cm1 - cm2 * vx) * d
    if speed > vl0 and d * vx > 0.0:  # speed limiter (vl0 is inf when there is none)
        drive *= max(0.0, (vlim - speed) * vlinv)
    frx = drive - croll * _tanh(vx / vroll) - cd * vx * abs(vx)
    if speed >= vkin:
        lam = 1.0
    elif speed <= vkmin:
        lam = 0.0
    else:
        s = (speed - vkmin) / (vkin - vkmin)
        lam = s * s * (3.0 - 2.0 * s)
    fx = fy = mz = 0.0
    if lam > 0.0:
        sd = delta if vx >= 0.0 else -delta
        af = sd - _atan((w * lf + vy) / speed)
        ar = _atan((w * lr - vy) / speed)
        ffy = df * _sin(cf * _atan(bf * af))
        fry = dr * _sin(cr * _atan(br * ar))
        cosd = _cos(delta)
        fx = frx - ffy * _sin(delta)
        fy = fry + ffy * cosd
        mz = ffy * lf * cosd - fry * lr
        if lam == 1.0:
            return fx, fy, mz
        fx *= lam
        fy *= lam
        mz *= lam
    # kinematic bicycle as accelerations, then as the body forces that produce them
    k = 1.0 - lam
    tand = _tan(delta)
    ax = frx / m
    kw = tand / L
    kr = lr * kw
    ay = kr * ax + (kr * vx - vy) / tau
    aw = kw * ax + (kw * vx - w) / tau
    fx += k * m * (ax - vy * w)
    fy += k * m * (ay + vx * w)
    mz += k * iz * aw
    return fx, fy, mz


def _longitudinal(c: Coeffs, vx: float, d: float, d_side: float) -> tuple[float, float, float]:
    """``F_rx`` of :func:`body_forces` (the same operations, the same bits) and its partial
    derivatives with respect to ``vx`` and ``d`` (one-sided at the kinks, see
    :func:`body_forces_jacobian`)."""
    cm1, cm2, croll, cd = c[10], c[11], c[12], c[13]
    vroll, vlim, vl0, vlinv = c[18], c[19], c[20], c[21]
    speed = abs(vx)
    sg = 1.0 if vx >= 0.0 else -1.0  # d speed / d vx
    cmv = cm1 - cm2 * vx
    drive = cmv * d
    drive_vx = -cm2 * d
    drive_d = cmv
    if speed > vl0 and (d if d != 0.0 else d_side) * vx > 0.0:
        raw = (vlim - speed) * vlinv
        if raw > 0.0:
            drive_vx = drive_vx * raw - drive * vlinv * sg
            drive_d = cmv * raw
            drive *= raw
        else:
            drive = drive_vx = drive_d = 0.0
    th = _tanh(vx / vroll)
    frx = drive - croll * th - cd * vx * abs(vx)
    frx_vx = drive_vx - croll * (1.0 - th * th) / vroll - 2.0 * cd * speed
    return frx, frx_vx, drive_d


def body_forces_jacobian(
    c: Coeffs, vx: float, vy: float, w: float, d: float, delta: float, d_side: float = 1.0
) -> tuple[tuple[float, float, float], tuple[tuple[float, ...], ...]]:
    """:func:`body_forces` and its Jacobian, analytically; scalar `math`.

    Returns ``((F_x, F_y, M_z), (dF_x, dF_y, dM_z))`` where each ``dF`` is the 5-tuple of
    partial derivatives with respect to ``(vx, vy, omega, d, delta)``. The forces are computed
    with the same operations as :func:`body_forces` (the same bits). Where the model has a
    kink the one-sided derivative is taken: at ``d = 0`` (the speed limiter acts only when the
    throttle pushes in the direction of travel) the side of ``d_side``'s sign, at ``vx = 0``
    the ``vx > 0`` side; at the limiter's cut-off (``g = 0``) the side where it is 0.
    """
    (m, iz, lf, lr, bf, cf, df, br, cr, dr, cm1, cm2, croll, cd, vkin, vkmin, tau, L, vroll,
     vlim, vl0, vlinv) = c  # fmt: skip
    speed = abs(vx)
    sg = 1.0 if vx >= 0.0 else -1.0  # d speed / d vx
    frx, frx_vx, frx_d = _longitudinal(c, vx, d, d_side)
    if speed >= vkin:
        lam, lam_vx = 1.0, 0.0
    elif speed <= vkmin:
        lam, lam_vx = 0.0, 0.0
    else:
        span = vkin - vkmin
        s = (speed - vkmin) / span
        lam = s * s * (3.0 - 2.0 * s)
        lam_vx = 6.0 * s * (1.0 - s) / span * sg
    fx = fy = mz = 0.0
    zero5: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    jx = jy = jz = zero5
    if lam > 0.0:
        sd = delta if vx >= 0.0 else -delta
        inv = 1.0 / speed
        qf = (w * lf + vy) / speed
        qr = (w * lr - vy) / speed
        af = sd - _atan(qf)
        ar = _atan(qr)
        tf = 1.0 / (1.0 + qf * qf)
        tr = 1.0 / (1.0 + qr * qr)
        xf, xr = bf * af, br * ar
        inf_, inr = cf * _atan(xf), cr * _atan(xr)
        ffy = df * _sin(inf_)
        fry = dr * _sin(inr)
        ffy_a = df * _cos(inf_) * cf * bf / (1.0 + xf * xf)
        fry_a = dr * _cos(inr) * cr * br / (1.0 + xr * xr)
        # d ffy / d (vx, vy, w, delta), d fry / d (vx, vy, w)
        f_vx, f_vy, f_w, f_dl = (
            ffy_a * tf * qf * inv * sg, -ffy_a * tf * inv, -ffy_a * tf * lf * inv, ffy_a * sg,
        )  # fmt: skip
        r_vx, r_vy, r_w = -fry_a * tr * qr * inv * sg, -fry_a * tr * inv, fry_a * tr * lr * inv
        sdl = _sin(delta)
        cosd = _cos(delta)
        fx = frx - ffy * sdl
        fy = fry + ffy * cosd
        mz = ffy * lf * cosd - fry * lr
        jx = (frx_vx - sdl * f_vx, -sdl * f_vy, -sdl * f_w, frx_d, -sdl * f_dl - ffy * cosd)
        jy = (r_vx + cosd * f_vx, r_vy + cosd * f_vy, r_w + cosd * f_w, 0.0,
              cosd * f_dl - ffy * sdl)  # fmt: skip
        lc = lf * cosd
        jz = (lc * f_vx - lr * r_vx, lc * f_vy - lr * r_vy, lc * f_w - lr * r_w, 0.0,
              lc * f_dl - ffy * lf * sdl)  # fmt: skip
        if lam == 1.0:
            return (fx, fy, mz), (jx, jy, jz)
        fx_dyn, fy_dyn, mz_dyn = fx, fy, mz
        fx *= lam
        fy *= lam
        mz *= lam
    else:
        fx_dyn = fy_dyn = mz_dyn = 0.0
    k = 1.0 - lam
    tand = _tan(delta)
    ax = frx / m
    kw = tand / L
    kr = lr * kw
    ay = kr * ax + (kr * vx - vy) / tau
    aw = kw * ax + (kw * vx - w) / tau
    fx += k * m * (ax - vy * w)  # the order of body_forces (the same bits)
    fy += k * m * (ay + vx * w)
    mz += k * iz * aw
    kx, ky, kz = m * (ax - vy * w), m * (ay + vx * w), iz * aw
    # derivatives of the kinematic forces (kx, ky, kz)
    ax_vx, ax_d = frx_vx / m, frx_d / m
    kw_dl = (1.0 + tand * tand) / L
    kr_dl = lr * kw_dl
    ay_dl = kr_dl * (ax + vx / tau)
    aw_dl = kw_dl * (ax + vx / tau)
    kx_v = (m * ax_vx, -m * w, -m * vy, m * ax_d, 0.0)
    ky_v = (m * (kr * ax_vx + kr / tau + w), -m / tau, m * vx, m * kr * ax_d, m * ay_dl)
    kz_v = (iz * (kw * ax_vx + kw / tau), 0.0, -iz / tau, iz * kw * ax_d, iz * aw_dl)
    # blend: F = lam F_dyn + (1 - lam) F_kin
    jx = tuple(lam * a + k * b for a, b in zip(jx, kx_v))
    jy = tuple(lam * a + k * b for a, b in zip(jy, ky_v))
    jz = tuple(lam * a + k * b for a, b in zip(jz, kz_v))
    if lam_vx != 0.0:
        jx = (jx[0] + lam_vx * (fx_dyn - kx), *jx[1:])
        jy = (jy[0] + lam_vx * (fy_dyn - ky), *jy[1:])
        jz = (jz[0] + lam_vx * (mz_dyn - kz), *jz[1:])
    return (fx, fy, mz), (jx, jy, jz)


def body_forces_jvp(
    c: Coeffs,
    vx: float,
    vy: float,
    w: float,
    d: float,
    delta: float,
    tangents: Sequence[tuple[float, float, float, float, float]],
    d_side: float = 1.0,
) -> tuple[tuple[float, float, float], list[tuple[float, float, float]]]:
    """:func:`body_forces` and its directional derivatives (forward mode).

    ``tangents`` are directions ``(dvx, dvy, domega, dd, ddelta)``; returns the forces (the
    same bits as :func:`body_forces`) and, per direction, ``(dF_x, dF_y, dM_z)`` = the
    Jacobian of :func:`body_forces_jacobian` times the direction, with its one-sided
    conventions. Cheaper than the full Jacobian for one or two directions; outside the
    dynamic range (``|vx| < v_kin``) it contracts :func:`body_forces_jacobian`.
    """
    (m, iz, lf, lr, bf, cf, df, br, cr, dr, cm1, cm2, croll, cd, vkin, vkmin, tau, L, vroll,
     vlim, vl0, vlinv) = c  # fmt: skip
    speed = abs(vx)
    if speed < vkin:
        f, (jx, jy, jz) = body_forces_jacobian(c, vx, vy, w, d, delta, d_side)
        out = []
        for t in tangents:
            out.append((
                jx[0] * t[0] + jx[1] * t[1] + jx[2] * t[2] + jx[3] * t[3] + jx[4] * t[4],
                jy[0] * t[0] + jy[1] * t[1] + jy[2] * t[2] + jy[3] * t[3] + jy[4] * t[4],
                jz[0] * t[0] + jz[1] * t[1] + jz[2] * t[2] + jz[3] * t[3] + jz[4] * t[4],
            ))  # fmt: skip
        return f, out
    sg = 1.0 if vx >= 0.0 else -1.0
    frx, frx_vx, drive_d = _longitudinal(c, vx, d, d_side)
    sd = delta if vx >= 0.0 else -delta
    inv = 1.0 / speed
    qf = (w * lf + vy) / speed
    qr = (w * lr - vy) / speed
    af = sd - _atan(qf)
    ar = _atan(qr)
    xf, xr = bf * af, br * ar
    inf_, inr = cf * _atan(xf), cr * _atan(xr)
    ffy = df * _sin(inf_)
    fry = dr * _sin(inr)
    # d ffy / d af, d fry / d ar, with the slip-angle factors 1 / (1 + q^2) / |vx|
    ffy_a = df * _cos(inf_) * cf * bf / (1.0 + xf * xf)
    fry_a = dr * _cos(inr) * cr * br / (1.0 + xr * xr)
    kf = inv / (1.0 + qf * qf)
    kr = inv / (1.0 + qr * qr)
    sdl = _sin(delta)
    cosd = _cos(delta)
    out = []
    for tvx, tvy, tw, td, tdl in tangents:
        t_ffy = ffy_a * (sg * tdl - kf * (tvy + lf * tw - qf * sg * tvx))
        t_fry = fry_a * kr * (lr * tw - tvy - qr * sg * tvx)
        t_frx = frx_vx * tvx + drive_d * td
        out.append((
            t_frx - sdl * t_ffy - ffy * cosd * tdl,
            t_fry + cosd * t_ffy - ffy * sdl * tdl,
            lf * (cosd * t_ffy - ffy * sdl * tdl) - lr * t_fry,
        ))  # fmt: skip
    return (frx - ffy * sdl, fry + ffy * cosd, ffy * lf * cosd - fry * lr), out


def _body_forces_np(
    c: Coeffs, vx: np.ndarray, vy: np.ndarray, w: np.ndarray, d: np.ndarray, delta: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised :func:`body_forces` over arrays of equal shape."""
    (m, iz, lf, lr, bf, cf, df, br, cr, dr, cm1, cm2, croll, cd, vkin, vkmin, tau, L, vroll,
     vlim, vl0, vlinv) = c  # fmt: skip
    speed = np.abs(vx)
    drive = (cm1 - cm2 * vx) * d
    if math.isfinite(vl0):
        limit = np.clip((vlim - speed) * vlinv, 0.0, 1.0)
        drive = np.where(d * vx > 0.0, drive * limit, drive)
    frx = drive - croll * np.tanh(vx / vroll) - cd * vx * np.abs(vx)
    s = np.clip((speed - vkmin) / (vkin - vkmin), 0.0, 1.0)
    lam = s * s * (3.0 - 2.0 * s)
    safe = np.maximum(speed, vkmin)
    sd = np.where(vx >= 0.0, delta, -delta)
    af = sd - np.arctan((w * lf + vy) / safe)
    ar = np.arctan((w * lr - vy) / safe)
    ffy = df * np.sin(cf * np.arctan(bf * af))
    fry = dr * np.sin(cr * np.arctan(br * ar))
    cosd = np.cos(delta)
    tand = np.tan(delta)
    ax = frx / m
    kw = tand / L
    kr = lr * kw
    ay = kr * ax + (kr * vx - vy) / tau
    aw = kw * ax + (kw * vx - w) / tau
    k = 1.0 - lam
    fx = lam * (frx - ffy * np.sin(delta)) + k * m * (ax - vy * w)
    fy = lam * (fry + ffy * cosd) + k * m * (ay + vx * w)
    mz = lam * (ffy * lf * cosd - fry * lr) + k * iz * aw
    return fx, fy, mz


def _split(state: ArrayLike, u: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    s = np.asarray(state, dtype=float)
    a = np.asarray(u, dtype=float)
    if s.shape[-1] != 6 or a.shape[-1] != 2:
        raise ValueError(
            f"state must have 6 entries and u 2 in the last axis, got {s.shape} and {a.shape}"
        )
    return s, a


def accelerations(
    state: ArrayLike, u: ArrayLike, params: CarParams, t_s: float = 1.0
) -> np.ndarray:
    """``(vx', vy', omega')`` of eq. 2 (with the low-speed blend); shape ``(..., 3)``.

    For a single state this runs in scalar `math` (a few microseconds).
    """
    s, a = _split(state, u)
    c = model_coeffs(params, float(t_s))
    if s.ndim == 1 and a.ndim == 1:
        x3, x4, x5 = float(s[3]), float(s[4]), float(s[5])
        f0, f1, f2 = body_forces(c, x3, x4, x5, float(a[0]), float(a[1]))
        return np.array((f0 / c[0] + x4 * x5, f1 / c[0] - x3 * x5, f2 / c[1]))
    lead = np.broadcast_shapes(s.shape[:-1], a.shape[:-1])
    vx, vy, w, d, delta = (
        np.broadcast_to(x, lead) for x in (s[..., 3], s[..., 4], s[..., 5], a[..., 0], a[..., 1])
    )
    fx, fy, mz = _body_forces_np(c, vx, vy, w, d, delta)
    return np.stack((fx / c[0] + vy * w, fy / c[0] - vx * w, mz / c[1]), axis=-1)


def derivatives(state: ArrayLike, u: ArrayLike, params: CarParams, t_s: float = 1.0) -> np.ndarray:
    """``d state / dt`` of eq. 2, shape like ``state`` (vectorised over leading axes).

    A single state is evaluated in scalar `math` (no numpy ufunc overhead)."""
    s, a = _split(state, u)
    if s.ndim == 1 and a.ndim == 1:
        x2, x3, x4, x5 = float(s[2]), float(s[3]), float(s[4]), float(s[5])
        c = model_coeffs(params, float(t_s))
        f0, f1, f2 = body_forces(c, x3, x4, x5, float(a[0]), float(a[1]))
        c2, s2 = math.cos(x2), math.sin(x2)
        return np.array((x3 * c2 - x4 * s2, x3 * s2 + x4 * c2, x5,
                         f0 / c[0] + x4 * x5, f1 / c[0] - x3 * x5, f2 / c[1]))  # fmt: skip
    acc = accelerations(state, u, params, t_s)
    phi, vx, vy, w = s[..., 2], s[..., 3], s[..., 4], s[..., 5]
    cp, sp = np.cos(phi), np.sin(phi)
    out = np.empty(np.broadcast_shapes(s.shape, acc.shape[:-1] + (6,)))
    out[..., 0] = vx * cp - vy * sp
    out[..., 1] = vx * sp + vy * cp
    out[..., 2] = w
    out[..., 3:] = acc
    return out


def slip_angles(state: ArrayLike, delta: ArrayLike, params: CarParams) -> np.ndarray:
    """Front and rear slip angles ``(alpha_f, alpha_r)`` (rad), shape ``(..., 2)``.

    Eq. 2's definitions, with ``|vx|`` floored at ``v_kin_min`` (and ``sgn(vx) delta``) so that
    they stay finite at standstill and have the right sign in reverse.
    """
    s = np.asarray(state, dtype=float)
    dl = np.asarray(delta, dtype=float)
    vx, vy, w = s[..., 3], s[..., 4], s[..., 5]
    safe = np.maximum(np.abs(vx), params.v_kin_min)
    sd = np.where(vx >= 0.0, dl, -dl)
    af = sd - np.arctan((w * params.l_f + vy) / safe)
    ar = np.arctan((w * params.l_r - vy) / safe)
    return np.stack((af, ar), axis=-1)


def step(
    state: ArrayLike,
    u: ArrayLike,
    params: CarParams,
    dt: float,
    t_s: float = 1.0,
    method: str = "rk4",
) -> np.ndarray:
    """Advance ``dt`` seconds with the input held: ``method`` "rk4" or "euler" (explicit)."""
    s = np.asarray(state, dtype=float)
    if method == "euler":
        return s + dt * derivatives(s, u, params, t_s)
    if method != "rk4":
        raise ValueError(f"unknown integration method {method!r}; valid: 'rk4', 'euler'")
    k1 = derivatives(s, u, params, t_s)
    k2 = derivatives(s + 0.5 * dt * k1, u, params, t_s)
    k3 = derivatives(s + 0.5 * dt * k2, u, params, t_s)
    k4 = derivatives(s + dt * k3, u, params, t_s)
    return s + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rollout(
    state0: ArrayLike,
    controls: ArrayLike,
    params: CarParams,
    dt: float,
    t_s: float = 1.0,
    substeps: int = 1,
    method: str = "rk4",
) -> np.ndarray:
    """States at the start and after each control in ``controls`` (shape ``(N, 2)``, held for
    ``dt`` each, integrated in ``substeps`` steps): array ``(N + 1, 6)``."""
    u = np.asarray(controls, dtype=float)
    if u.ndim != 2 or u.shape[1] != 2:
        raise ValueError(f"controls must have shape (N, 2), got {u.shape}")
    out = np.empty((len(u) + 1, 6))
    out[0] = np.asarray(state0, dtype=float)
    h = dt / substeps
    s = out[0].copy()
    for i in range(len(u)):
        for _ in range(substeps):
            s = step(s, u[i], params, h, t_s, method)
        out[i + 1] = s
    return out
