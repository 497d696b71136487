"""The reference ODE (eq. 2) with its low-speed blend."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mjrace.vehicle import dynamics as dyn
from mjrace.vehicle import load_car
from mjrace.vehicle.tire import pacejka


@pytest.fixture(scope="module")
def h2h():
    return load_car("h2h")


def test_high_speed_matches_eq2_literally(h2h) -> None:
    p = h2h
    x = np.array([1.0, 2.0, 0.3, 8.0, 0.4, 0.7])
    d, delta = 0.6, 0.15
    vx, vy, w = x[3:]
    af = delta - math.atan((w * p.l_f + vy) / vx)
    ar = math.atan((w * p.l_r - vy) / vx)
    ffy = pacejka(af, p.B_f, p.C_f, p.D_f)
    fry = pacejka(ar, p.B_r, p.C_r, p.D_r)
    frx = (p.C_m1 - p.C_m2 * vx) * d - p.C_roll - p.C_d * vx**2
    expect = [
        vx * math.cos(x[2]) - vy * math.sin(x[2]),
        vx * math.sin(x[2]) + vy * math.cos(x[2]),
        w,
        (frx - ffy * math.sin(delta) + p.m * vy * w) / p.m,
        (fry + ffy * math.cos(delta) - p.m * vx * w) / p.m,
        (ffy * p.l_f * math.cos(delta) - fry * p.l_r) / p.I_z,
    ]
    assert np.allclose(dyn.derivatives(x, [d, delta], p), expect)
    assert np.allclose(dyn.slip_angles(x, delta, p), [af, ar])


def test_batch_equals_scalar(h2h) -> None:
    rng = np.random.default_rng(0)
    states = rng.normal(size=(50, 6)) * [5, 5, 2, 6, 1, 2]
    u = rng.uniform(-1, 1, size=(50, 2)) * [1, h2h.delta_max]
    batch = dyn.derivatives(states, u, h2h)
    single = np.array([dyn.derivatives(s, a, h2h) for s, a in zip(states, u)])
    assert np.allclose(batch, single)
    assert dyn.accelerations(states, u[0], h2h).shape == (50, 3)


@pytest.mark.parametrize("name", ["h2h", "orca", "formula"])
def test_low_speed_no_nan_and_continuous(name) -> None:
    p = load_car(name)
    vxs = np.linspace(-2 * p.v_kin, 2 * p.v_kin, 2001)
    states = np.zeros((len(vxs), 6))
    states[:, 3] = vxs
    states[:, 4] = 0.05 * p.v_kin
    states[:, 5] = 0.1 * p.v_kin / p.wheelbase
    acc = dyn.accelerations(states, [0.5, 0.5 * p.delta_max], p)
    assert np.isfinite(acc).all()
    jumps = np.abs(np.diff(acc, axis=0)).max(axis=0)
    scale = np.abs(acc).max(axis=0) + 1e-12
    assert (jumps / scale < 0.05).all(), jumps / scale  # no steps, not even at vx = 0


def test_standstill_start_stop_and_reverse(h2h) -> None:
    p = h2h
    dt = 0.01
    s = np.zeros(6)
    # full throttle from rest with steering: moves forward and turns left
    traj = dyn.rollout(s, np.tile([1.0, 0.2], (100, 1)), p, dt)
    assert np.isfinite(traj).all() and traj[-1, 3] > 5 and traj[-1, 2] > 0
    # brake through zero into reverse, no spikes in yaw rate
    traj2 = dyn.rollout(traj[-1], np.tile([-1.0, 0.2], (200, 1)), p, dt)
    assert np.isfinite(traj2).all() and traj2[-1, 3] < -1
    assert np.abs(np.diff(traj2[:, 5])).max() < 0.5 * np.abs(traj2[:, 5]).max()
    # reversing with left steering turns the car clockwise (kinematic bicycle)
    assert traj2[-1, 5] < 0
    # coasting with rolling resistance stops and stays stopped (orca has C_roll > 0)
    o = load_car("orca")
    t3 = dyn.rollout([0, 0, 0, 1.0, 0, 0], np.zeros((400, 2)), o, 0.005)
    assert abs(t3[-1, 3]) < 0.01 and np.isfinite(t3).all()


def test_reverse_lateral_force_opposes_slip(h2h) -> None:
    acc = dyn.accelerations([0, 0, 0, -8.0, 0.5, 0.0], [0.0, 0.0], h2h)
    assert acc[1] < 0  # lateral slip to the left is pushed back, also in reverse


def test_rk4_converges_and_euler_close(h2h) -> None:
    u = np.tile([0.5, 0.25], (100, 1))
    s0 = [0, 0, 0, 6.0, 0, 0]
    fine = dyn.rollout(s0, u, h2h, 0.02, substeps=20)
    coarse = dyn.rollout(s0, u, h2h, 0.02, substeps=2)
    euler = dyn.rollout(s0, u, h2h, 0.02, substeps=4, method="euler")
    dist = np.linalg.norm(np.diff(fine[:, :2], axis=0), axis=1).sum()
    assert np.linalg.norm(coarse[-1, :2] - fine[-1, :2]) < 1e-3 * dist
    assert np.linalg.norm(euler[-1, :2] - fine[-1, :2]) < 2e-2 * dist
    with pytest.raises(ValueError, match="method"):
        dyn.step(s0, [0, 0], h2h, 0.01, method="rk7")
    with pytest.raises(ValueError, match="shape"):
        dyn.rollout(s0, np.zeros((3, 3)), h2h, 0.01)


def test_tire_scale_changes_lateral_response(h2h) -> None:
    s = [0, 0, 0, 10.0, 0.0, 0.0]
    a1 = dyn.accelerations(s, [0.0, 0.3], h2h, t_s=1.0)
    a0 = dyn.accelerations(s, [0.0, 0.3], h2h, t_s=0.0)
    assert a0[1] > a1[1] > 0  # softer curriculum tire: more grip at large slip


def test_accelerations_is_cheap(h2h) -> None:
    import time

    s = np.array([0, 0, 0, 8.0, 0.1, 0.3])
    u = np.array([0.3, 0.1])
    t0 = time.perf_counter()
    for _ in range(2000):
        dyn.accelerations(s, u, h2h)
    per_call = (time.perf_counter() - t0) / 2000
    assert per_call < 100e-6  # a few microseconds normally; generous on a shared machine


def test_speed_limiter_caps_top_speed_and_leaves_braking(h2h) -> None:
    import dataclasses

    p = h2h
    assert p.v_limit == pytest.approx(21.0) and p.v_limit - p.v_limit_band == pytest.approx(p.v_max)
    free = dataclasses.replace(p, v_limit=0.0)  # eq. 2 as printed: no top speed below 60 m/s

    def straight(params, d, v0, n=1500, dt=0.005):
        s = np.array([0.0, 0.0, 0.0, v0, 0.0, 0.0])
        for _ in range(n):
            s = dyn.step(s, [d, 0.0], params, dt)
        return s[3]

    assert straight(free, 1.0, 15.0) > 40.0
    top = straight(p, 1.0, 15.0)
    assert p.v_max < top <= p.v_limit + 1e-6  # full drive up to v_max, none at v_limit
    assert straight(p, -1.0, -15.0) >= -p.v_limit - 1e-6  # reversing is limited too
    # below the band the drive force is eq. 2's; braking above the limit is eq. 2's
    for vx, d in ((10.0, 1.0), (p.v_max, 1.0), (25.0, -1.0), (-25.0, 1.0)):
        x = np.array([0.0, 0.0, 0.0, vx, 0.0, 0.0])
        assert dyn.derivatives(x, [d, 0.0], p)[3] == pytest.approx(dyn.derivatives(x, [d, 0.0], free)[3])
    x = np.array([0.0, 0.0, 0.0, 25.0, 0.0, 0.0])
    assert dyn.derivatives(x, [1.0, 0.0], p)[3] == pytest.approx(0.0)  # no drive above the limit
    x[3] = p.v_limit - 0.5 * p.v_limit_band  # half way through the band: half the drive
    half = dyn.derivatives(x, [1.0, 0.0], p)[3]
    assert half == pytest.approx(0.5 * dyn.derivatives(x, [1.0, 0.0], free)[3])
    # the vectorised model applies the same limiter
    states = np.zeros((4, 6))
    states[:, 3] = [10.0, 20.5, 25.0, -20.5]
    batch = dyn.derivatives(states, [1.0, 0.0], p)
    assert np.allclose(batch, [dyn.derivatives(s, [1.0, 0.0], p) for s in states])
