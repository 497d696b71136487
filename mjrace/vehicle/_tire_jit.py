"""The numba half of :mod:`mjrace.vehicle.native_tire`: the tire kernel (compiled from
:func:`mjrace.vehicle.dynamics.body_forces` itself) and the ``mjcb_control`` dispatcher.

Imported only when the first native callback is needed (numba's import costs about 0.5 s).
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import carray, cfunc, njit, types
from numba.extending import intrinsic

from mjrace.vehicle.car_mjcf import CTRL_RANGE
from mjrace.vehicle.dynamics import body_forces
from mjrace.vehicle.native_tire import CAR_FLOATS, CAR_INTS, ROW

_CTRL_LO, _CTRL_HI = CTRL_RANGE


@intrinsic
def _ptr_to_int(typingctx, ptr):  # type: ignore[no-untyped-def]
    sig = types.int64(types.voidptr)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.ptrtoint(args[0], ir.IntType(64))

    return sig, codegen


@intrinsic
def _f64_ptr(typingctx, addr):  # type: ignore[no-untyped-def]
    sig = types.CPointer(types.float64)(types.int64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

    return sig, codegen


@intrinsic
def _i64_ptr(typingctx, addr):  # type: ignore[no-untyped-def]
    sig = types.CPointer(types.int64)(types.int64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

    return sig, codegen


_forces_nb = njit(cache=True)(body_forces)


@njit(cache=True)
def _clamp_nb(x: float) -> float:
    if not np.isfinite(x):
        return 0.0
    return _CTRL_HI if x > _CTRL_HI else (_CTRL_LO if x < _CTRL_LO else x)


@njit(cache=True)
def tire_kernel(n, xmat, qvel, ctrl, qfrc, ints, prm, sd):  # type: ignore[no-untyped-def]
    """Every car's generalized tire force into ``qfrc`` (the body of
    :meth:`mjrace.vehicle.callback.TireForces.__call__`, line for line; the load-sensitive
    peaks as :func:`mjrace.vehicle.callback.loaded_coeffs`)."""
    for i in range(n):
        r = ints[i, 0]
        b = ints[i, 1]
        k = ints[i, 2]
        ld = ints[i, 3]
        p = prm[i]
        kf = kr = 1.0
        if ld >= 0:
            kf = (sd[ld] + sd[ld + 1]) / p[23]
            kr = (sd[ld + 2] + sd[ld + 3]) / p[24]
        d = ctrl[k]
        s = ctrl[k + 1]
        if not (_CTRL_LO <= d <= _CTRL_HI):
            d = _clamp_nb(d)
        if not (_CTRL_LO <= s <= _CTRL_HI):
            s = _clamp_nb(s)
        exx, eyx = xmat[r], xmat[r + 1]
        exy, eyy = xmat[r + 3], xmat[r + 4]
        exz, eyz = xmat[r + 6], xmat[r + 7]
        v0, v1, v2 = qvel[b], qvel[b + 1], qvel[b + 2]
        vx = exx * v0 + exy * v1 + exz * v2
        vy = eyx * v0 + eyy * v1 + eyz * v2
        if ld >= 0:
            c = (p[0], p[1], p[2], p[3], p[4], p[5], p[6] * kf, p[7], p[8], p[9] * kr, p[10],
                 p[11], p[12], p[13], p[14], p[15], p[16], p[17], p[18], p[19], p[20], p[21])  # fmt: skip
        else:
            c = (p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8], p[9], p[10], p[11],
                 p[12], p[13], p[14], p[15], p[16], p[17], p[18], p[19], p[20], p[21])  # fmt: skip
        fx, fy, mz = _forces_nb(c, vx, vy, qvel[b + 5], d, s * p[22])
        qfrc[b] = fx * exx + fy * eyx
        qfrc[b + 1] = fx * exy + fy * eyy
        qfrc[b + 2] = fx * exz + fy * eyz
        qfrc[b + 3] = 0.0
        qfrc[b + 4] = 0.0
        qfrc[b + 5] = mz


@njit(cache=True)
def _dispatch_row(tab, j):  # type: ignore[no-untyped-def]
    n = tab[j, 5]
    ints = carray(_i64_ptr(tab[j, 6]), (n, CAR_INTS))
    prm = carray(_f64_ptr(tab[j, 7]), (n, CAR_FLOATS))
    # array views just long enough for the largest offset the cars read or write
    hx = hv = hu = hs = 0
    for i in range(n):
        hx = max(hx, ints[i, 0] + 9)
        hv = max(hv, ints[i, 1] + 6)
        hu = max(hu, ints[i, 2] + 2)
        hs = max(hs, ints[i, 3] + 4)  # 3 when no car reads loads: a view never indexed
    xmat = carray(_f64_ptr(tab[j, 1]), (hx,))
    qvel = carray(_f64_ptr(tab[j, 2]), (hv,))
    ctrl = carray(_f64_ptr(tab[j, 3]), (hu,))
    qfrc = carray(_f64_ptr(tab[j, 4]), (hv,))
    sd = carray(_f64_ptr(tab[j, 8]), (hs,))
    tire_kernel(n, xmat, qvel, ctrl, qfrc, ints, prm, sd)


@njit(cache=True)
def _serve(head_addr, data_addr):  # type: ignore[no-untyped-def]
    """The forces of the data at ``data_addr`` when the table behind ``head_addr`` has it;
    False when it does not (the caller then falls back)."""
    head = carray(_i64_ptr(head_addr), (2,))
    n = head[0]
    tab = carray(_i64_ptr(head[1]), (n, ROW))
    for j in range(n):
        if tab[j, 0] == data_addr:
            _dispatch_row(tab, j)
            return True
    return False


def compile_dispatcher(head_addr: int, fallback: object) -> object:
    """numba cfunc ``void(const mjModel*, mjData*)`` over the table at ``head_addr``."""

    @cfunc(types.void(types.voidptr, types.voidptr))
    def dispatch(m, d):  # type: ignore[no-untyped-def]
        if not _serve(head_addr, _ptr_to_int(d)):
            fallback(m, d)

    return dispatch.ctypes
