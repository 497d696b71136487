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
