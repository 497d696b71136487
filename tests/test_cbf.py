"""CBF shield: pass-through of safe commands, lambda decay, and wall avoidance in the World."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import wall_contact

from mjrace.control.agent import AgentContext, AgentObservation
from mjrace.control.cbf import CBFConfig, CBFShield
from mjrace.control.shielded_agent import ShieldedAgent
from mjrace.errors import ConfigError
from mjrace.tracks import Track
from mjrace.vehicle import load_car


def stadium(straight: float = 200.0, radius: float = 30.0, half_width: float = 3.5) -> Track:
    """A stadium oval with long straights (ccw; the first straight heads +x at y = -radius)."""
    per = 2 * straight + 2 * np.pi * radius
    pts = []
    for s in np.linspace(0.0, per, 600, endpoint=False):
        if s < straight:
            pts.append((s - straight / 2, -radius))
        elif s < straight + np.pi * radius:
            a = (s - straight) / radius - np.pi / 2
            pts.append((straight / 2 + radius * np.cos(a), radius * np.sin(a)))
        elif s < 2 * straight + np.pi * radius:
            pts.append((straight / 2 - (s - straight - np.pi * radius), radius))
        else:
            a = (s - 2 * straight - np.pi * radius) / radius + np.pi / 2
            pts.append((-straight / 2 + radius * np.cos(a), radius * np.sin(a)))
    return Track(np.array(pts), half_width, half_width, name="stadium")


@pytest.fixture(scope="module")
def track() -> Track:
    return stadium()


@pytest.fixture(scope="module")
def car():
    return load_car("h2h")


def state_at(track: Track, s: float, e: float, mu: float, v: float) -> np.ndarray:
    p = track.to_cartesian(s, e)
    return np.array([p[0], p[1], float(track.heading(s)) + mu, v, 0.0, 0.0])


def test_safe_command_passes_unchanged(track, car):
    shield = CBFShield(track, car, CBFConfig())
    for u_ref in ([0.3, 0.0], [1.0, 0.1], [-0.5, -0.2]):
        u, info = shield.filter(state_at(track, 20.0, 0.0, 0.0, 6.0), np.array(u_ref))
        assert np.array_equal(u, np.asarray(u_ref))
        assert info["interference"] == 0.0 and not info["active"]
        assert info["violation_left"] == 0.0 and info["violation_right"] == 0.0
        assert info["h_left"] == pytest.approx(3.5 - 0.15 - 0.225, abs=1e-3)


def test_unsafe_command_is_corrected_minimally(track, car):
    shield = CBFShield(track, car, CBFConfig())
    st = state_at(track, 20.0, 1.5, 0.3, 10.0)  # near the left wall, heading into it
    u, info = shield.filter(st, np.array([1.0, 1.0]))
    assert info["active"] and info["qp_solves"] >= 1 and not info["solver_failed"]
    assert info["violation_left"] > 0.0 and info["residual_left"] < 1e-3
    assert u[1] < 1.0 and info["interference"] == pytest.approx(np.linalg.norm(u - [1.0, 1.0]))
    # The right wall is far: steering is not pushed all the way to the right.
    assert u[1] > -1.0
    ev = shield.evaluate(st, u)
    assert min(ev["psi_left"], ev["psi_left_end"]) > -1e-3


def test_mirror_symmetry(track, car):
    """Mirrored situations (left wall vs right wall) get mirrored steering on a straight."""
    sh = CBFShield(track, car, CBFConfig())
    u_l, _ = sh.filter(state_at(track, 20.0, 1.5, 0.3, 10.0), np.array([1.0, 1.0]))
    sh.reset()
    u_r, _ = sh.filter(state_at(track, 20.0, -1.5, -0.3, 10.0), np.array([1.0, -1.0]))
    assert u_l[1] == pytest.approx(-u_r[1], abs=2e-2)
    assert u_l[0] == pytest.approx(u_r[0], abs=2e-2)


def test_lambdas_decay_with_t_s(track, car):
    cfg = CBFConfig(lambda1_0=0.4, lambda2_0=0.2)
    sh = CBFShield(track, car, cfg)
    sh.set_t_s(0.25)
    assert sh.lambda1 == pytest.approx(0.3) and sh.lambda2 == pytest.approx(0.15)
    sh.set_t_s(1.0)
    assert sh.lambda1 == 0.0 and sh.lambda2 == 0.0
    # At t_s = 1 psi = h does not depend on u: even a wall-bound command passes.
    st = state_at(track, 20.0, 1.5, 0.3, 10.0)
    u, info = sh.filter(st, np.array([1.0, 1.0]))
    assert np.array_equal(u, [1.0, 1.0]) and not info["active"]


@pytest.mark.parametrize(
    "kwargs",
    [{"lambda1_0": -1.0}, {"K_viol": 0.0}, {"footprint": "circle"}, {"scan_points": 1}],
)
def test_bad_config_is_rejected(kwargs):
    with pytest.raises(ConfigError):
        CBFConfig(**kwargs)


def _drive_at_wall(world, track, shield, starts, seconds: float = 3.0) -> list[bool]:
    """For each start ``(e, mu, v, side)``: full throttle, full lock towards ``side``'s wall."""
    hits = []
    for e0, mu, v, side in starts:
        st = state_at(track, 10.0, e0, mu, v)
        world.reset(poses=[(st[0], st[1], st[2], v)])
        if shield is not None:
            shield.reset()
        hit = False
        for _ in range(int(round(seconds / world.control_dt))):
            u = np.array([1.0, float(side)])
            if shield is not None:
                u, _ = shield.filter(world.car_states()[0], u)
            world.step(u[None])
            if wall_contact(world):
                hit = True
                break
        hits.append(hit)
    return hits


STARTS_SMALL = [(0.0, 0.0, 8.0, 1), (1.5, 0.3, 12.0, 1), (-1.5, -0.3, 8.0, -1), (0.0, 0.2, 3.0, -1)]


def _starts_many():
    out = []
    for side in (1, -1):
        for e0 in (-1.5, 0.0, 1.5):
            for mu in (0.0, 0.3):
                for v in (3.0, 8.0, 12.0):
                    out.append((side * e0, side * mu, v, side))
    return out


@pytest.fixture(scope="module")
def world(track):
    from mjrace.sim.world import World

    w = World(track, cars=["h2h"], control_dt=0.02)
    yield w
    w.close()


def test_shield_keeps_car_off_the_wall_in_world(world, track):
    shield = CBFShield(
        track, world.cars[0], CBFConfig(), control_dt=world.control_dt, tire_t_s_init=world.t_s
    )
    assert _drive_at_wall(world, track, None, STARTS_SMALL) == [True] * len(STARTS_SMALL)
    assert _drive_at_wall(world, track, shield, STARTS_SMALL) == [False] * len(STARTS_SMALL)


@pytest.mark.slow
@pytest.mark.parametrize("t_s", [0.0, 1.0])
def test_shield_many_starts_in_world(world, track, t_s):
    world.set_tire_scale(t_s)
    try:
        starts = _starts_many()
        shield = CBFShield(
            track,
            world.cars[0],
            CBFConfig(),
            control_dt=world.control_dt,
            t_s_init=0.0,
            tire_t_s_init=t_s,
        )
        shielded = _drive_at_wall(world, track, shield, starts)
        assert not any(shielded), [s for s, h in zip(starts, shielded) if h]
        bare = _drive_at_wall(world, track, None, starts)
        assert sum(bare) >= len(starts) * 3 // 4
    finally:
        world.set_tire_scale(1.0)


class _WallSeeker:
    """Agent that always drives full throttle and full left lock."""

    name = "wall-seeker"

    def reset(self, context, seed=None):
        pass

    def act(self, observation):
        return np.array([1.0, 1.0])


def test_shielded_agent_wraps_any_agent(world, track):
    agent = ShieldedAgent(_WallSeeker(), CBFConfig())
    agent.set_t_s(0.0, tire_t_s=world.t_s)
    ctx = AgentContext(track=track, car=world.cars[0], control_dt=world.control_dt, n_cars=1)
    agent.reset(ctx, seed=0)
    assert agent.name == "wall-seeker+cbf"
    st = state_at(track, 10.0, 0.0, 0.0, 8.0)
    world.reset(poses=[(st[0], st[1], st[2], 8.0)])
    interfered = 0
    for _ in range(100):
        u = agent.act(AgentObservation(states=world.car_states()))
        interfered += agent.last_info["active"]
        world.step(u[None])
        assert not wall_contact(world)
    assert interfered > 0


# ---------------------------------------------------------------- fast path vs reference
def _random_cases(track, n: int, seed: int):
    """States and commands over the whole track: offsets up to the walls, heading errors,
    speeds from the kinematic blend to 25 m/s, and commands biased towards the nearer wall
    (so that about half need a QP), plus the bench's wall-bound starts."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        s = float(rng.uniform(0.0, track.length))
        w = float(min(track.width_left(s), track.width_right(s)))
        e = float(rng.uniform(-0.8, 0.8) * w)
        mu = float(rng.uniform(-0.5, 0.5))
        v = float(rng.choice([rng.uniform(1.0, 4.0), rng.uniform(4.0, 25.0)]))
        p = track.to_cartesian(s, e)
        st = np.array(
            [p[0], p[1], float(track.heading(s)) + mu, v, rng.normal() * 0.3, rng.normal() * 0.5]
        )
        side = 1.0 if e + 2.0 * mu > 0 else -1.0
        if rng.random() < 0.5:
            u = np.array([rng.uniform(0.3, 1.0), side * rng.uniform(0.5, 1.0)])
        else:
            u = rng.uniform(-1.0, 1.0, 2)
        out.append((s, st, u))
    for e0, mu, v, side in [(0.0, 0.0, 8.0, 1), (1.5, 0.3, 12.0, 1), (-1.5, -0.3, 5.0, -1)]:
        out.append((10.0, state_at(track, 10.0, e0, mu, v), np.array([1.0, float(side)])))
    return out


def _registry_track():
    from mjrace.tracks import get_track

    return get_track("paper16-cw-steep-3")


@pytest.mark.parametrize("which", ["stadium", "paper16-cw-steep-3"])
@pytest.mark.parametrize("t_s", [0.0, 0.5])
def test_fast_path_matches_the_reference_method(track, car, which, t_s):
    """The analytic path (prepared rows, analytic derivatives, OSQP's solver object) against
    ``reference=True`` (the straightforward evaluation and finite differences of before).

    * psi rows: the same operations, so equal to round-off (checked to 1e-9).
    * Derivatives: analytic = the limit of the finite differences; against a 1e-6 step they
      agree to 1e-4 (relative to the row's scale), against the default 1e-3 step they differ
      by O(fd_step) times the curvature of psi in u (observed up to ~3 % on the steering
      column at the end of the hold), which is why commands are not bit-identical.
    * Commands from a fresh shield: the QP's solution moves with its constraint matrix, so
      the commands differ by O(fd_step) as well: observed <= 1.4e-3 on these cases; the check
      allows 5 fd_step (5e-3). Safety (the residual violation of the returned command): as
      often better as worse, by at most 1.4e-3 m in a case (allowed 2 fd_step), and the sum
      over all cases within 1 mm of the reference's (observed within 0.3 mm).
    """
    trk = track if which == "stadium" else _registry_track()
    tire = 1.0 if t_s == 0.0 else 0.5
    fast = CBFShield(trk, car, CBFConfig(), control_dt=0.02, t_s_init=t_s, tire_t_s_init=tire)
    ref = CBFShield(
        trk, car, CBFConfig(), control_dt=0.02, t_s_init=t_s, tire_t_s_init=tire, reference=True
    )
    fine = CBFShield(
        trk,
        car,
        CBFConfig(fd_step=1e-6),
        control_dt=0.02,
        t_s_init=t_s,
        tire_t_s_init=tire,
        reference=True,
    )
    rng = np.random.default_rng(7)
    n_qp, du, res_f, res_r = 0, [], [], []
    for s, st, u in _random_cases(trk, 150, seed=3 if which == "stadium" else 4):
        # rows and derivatives at the command and at a random one
        g, _ = fast._local(st, s)
        fast._setup_call(g)
        for d, sv in (tuple(u), tuple(rng.uniform(-1.0, 1.0, 2))):
            psi_ref = ref._evaluate(g, d, sv)
            assert np.allclose(fast._rows(g, d, sv), psi_ref, rtol=0.0, atol=1e-9)
            psi, cols = fast._rows_jac(g, d, sv)
            assert np.allclose(psi, psi_ref, rtol=0.0, atol=1e-9)
            G = np.array(cols).T
            G_fine = fine._gradient(g, np.array([d, sv]), fine._evaluate(g, d, sv))
            scale = 1.0 + np.abs(G_fine)
            # the 1e-6 step itself carries ~1e-5 relative round-off and may straddle a kink
            assert np.max(np.abs(G - G_fine) / scale) < 1e-4, (st, d, sv)
        # filtered commands from fresh shields
        fast.reset()
        ref.reset()
        u_f, i_f = fast.filter(st, u, s_hint=s)
        u_r, i_r = ref.filter(st, u, s_hint=s)
        assert i_f["qp_solves"] == 0 or i_r["qp_solves"] > 0
        if i_r["qp_solves"]:
            n_qp += 1
        for k in ("violation_left", "violation_right", "h_left", "h_right"):
            assert i_f[k] == pytest.approx(i_r[k], abs=1e-9)
        du.append(float(np.max(np.abs(u_f - u_r))))
        for k in ("residual_left", "residual_right"):
            res_f.append(i_f[k])
            res_r.append(i_r[k])
            # the residual moves with the command's O(fd_step) difference, either way
            assert i_f[k] <= i_r[k] + 2 * CBFConfig().fd_step, (st, u, i_f[k], i_r[k])
    assert n_qp >= 20  # the sample exercises the QP
    assert max(du) <= 5 * CBFConfig().fd_step, max(du)
    # not worse overall: the summed residual (some 300 values, ~5-40 m in all) within 1 mm
    assert sum(res_f) <= sum(res_r) + 1e-3, (sum(res_f), sum(res_r))


def test_body_forces_derivatives_match_finite_differences(car):
    from mjrace.vehicle import load_car
    from mjrace.vehicle.dynamics import (
        body_forces,
        body_forces_jacobian,
        body_forces_jvp,
        model_coeffs,
    )

    rng = np.random.default_rng(0)
    for params in (car, load_car("formula")):
        kinks = [params.v_kin, params.v_kin_min, params.v_limit]
        for t_s in (0.0, 1.0):
            c = model_coeffs(params, t_s)
            for _ in range(300):
                vx = float(rng.choice([rng.uniform(-25.0, 25.0), rng.uniform(0.5, 6.0)]))
                if min(abs(abs(vx) - k) for k in kinks) < 1e-3:
                    continue
                x = [vx, float(rng.normal()), float(rng.normal()),
                     float(rng.uniform(-1.0, 1.0)), float(rng.uniform(-1, 1) * params.delta_max)]  # fmt: skip
                if abs(x[3]) < 1e-3:
                    continue
                f, J = body_forces_jacobian(c, *x)
                assert f == body_forces(c, *x)  # the same bits
                tangents = (tuple(rng.normal(size=5)), tuple(rng.normal(size=5)))
                f2, T = body_forces_jvp(c, *x, tangents)
                assert f2 == f
                Jn = np.array(J)
                np.testing.assert_allclose(
                    np.array(T), (Jn @ np.array(tangents).T).T, rtol=1e-9, atol=1e-9
                )
                for j in range(5):
                    h = 1e-6 * max(1.0, abs(x[j]))
                    xp, xm = list(x), list(x)
                    xp[j] += h
                    xm[j] -= h
                    fd = (np.array(body_forces(c, *xp)) - np.array(body_forces(c, *xm))) / (2 * h)
                    np.testing.assert_allclose(Jn[:, j], fd, rtol=1e-4, atol=1e-3 * (1 + abs(fd).max()))


def test_user_acceleration_model_uses_the_reference_method(track, car):
    """A user model gets the finite-difference path and the same commands as reference=True
    with the built-in model it wraps."""
    from mjrace.vehicle.dynamics import accelerations

    user = CBFShield(track, car, CBFConfig(), accelerations=accelerations, tire_t_s_init=1.0)
    ref = CBFShield(track, car, CBFConfig(), tire_t_s_init=1.0, reference=True)
    assert not user._analytic and not ref._analytic
    st = state_at(track, 20.0, 1.5, 0.3, 10.0)
    u_a, i_a = user.filter(st, np.array([1.0, 1.0]))
    u_b, i_b = ref.filter(st, np.array([1.0, 1.0]))
    assert i_a["qp_solves"] > 0
    np.testing.assert_allclose(u_a, u_b, atol=1e-9)


def test_shield_is_deterministic(track, car):
    st = state_at(track, 20.0, 1.5, 0.3, 10.0)
    outs = []
    for _ in range(2):
        sh = CBFShield(track, car, CBFConfig(), tire_t_s_init=1.0)
        seq = []
        for k in range(5):
            u, _ = sh.filter(st + [0.0, 0.05 * k, 0.0, 0.0, 0.0, 0.0], np.array([1.0, 1.0]))
            seq.append(u)
        outs.append(np.array(seq))
    assert np.array_equal(outs[0], outs[1])
