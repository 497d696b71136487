"""Plan paths (OffsetPath), the reverse-out recovery, and the mcts-lqr agent in the World."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from helpers import car_state, wall_contact

from mjrace.agents import make_agent
from mjrace.control.agent import AgentContext, AgentObservation
from mjrace.control.hierarchical import HierarchicalAgent
from mjrace.control.lqr import LQRAgent
from mjrace.control.offset_path import (
    OffsetPath,
    OffsetPathConfig,
    raceline_speeds,
    smoothstep_deviation,
)
from mjrace.control.recovery import Recovery, RecoveryConfig
from mjrace.errors import ConfigError
from mjrace.tracks.registry import get_track
from mjrace.vehicle import load_car


@pytest.fixture(scope="module")
def car():
    return load_car("h2h")


@pytest.fixture(scope="module")
def test0(car):
    from mjrace.raceline import compute_raceline

    track = get_track("test-0")
    return track, compute_raceline(track, car=car)


def _wrap(a):
    return np.angle(np.exp(1j * np.asarray(a)))


def _at(path, s):
    return np.array([path.at(float(x)) for x in s])


def _zeros(track, cfg=None):
    return np.zeros(len(track.sample((cfg or OffsetPathConfig()).step_m)))


# ------------------------------------------------------------------------------------ OffsetPath


@pytest.mark.parametrize("name", ["oval", "test-0"])
def test_zero_offset_reproduces_the_centerline(name, car):
    track = get_track(name)
    path = OffsetPath(track, car, _zeros(track))
    s = np.linspace(0.0, track.length, 613, endpoint=False) + 0.37  # off the grid too
    e, psi, kappa = _at(path, s).T
    assert np.all(e == 0.0)
    assert np.max(np.abs(_wrap(psi - track.heading(s)))) < 0.01
    kc = track.curvature(s)
    assert np.max(np.abs(kappa - kc)) < 0.02 * np.max(np.abs(kc)) + 1e-3


@pytest.mark.parametrize("e0", [1.0, -1.5])
def test_constant_offset_is_the_parallel_curve(e0, car):
    track = get_track("oval")  # ccw, |kappa| < 0.08: 1 - kappa e stays well away from 0
    path = OffsetPath(track, car, np.full(len(_zeros(track)), e0))
    s = np.linspace(0.0, track.length, 401, endpoint=False) + 0.11
    e, psi, kappa = _at(path, s).T
    np.testing.assert_allclose(e, e0)
    # Same heading as the centerline; curvature of the offset curve kappa / (1 - kappa e).
    assert np.max(np.abs(_wrap(psi - track.heading(s)))) < 0.005
    kc = track.curvature(s)
    np.testing.assert_allclose(kappa, kc / (1.0 - kc * e0), atol=1e-3)
    # Inside the turn (left on a ccw track) the curve is tighter, so slower.
    inner = OffsetPath(track, car, np.full(len(_zeros(track)), 2.0))
    outer = OffsetPath(track, car, np.full(len(_zeros(track)), -2.0))
    assert np.all(np.abs(inner.kappa) > np.abs(outer.kappa))
    assert inner.v.min() < outer.v.min()


def test_offsets_are_kept_inside_the_track(car):
    track = get_track("oval")
    cfg = OffsetPathConfig()
    half = 0.5 * car.width + cfg.edge_margin_m
    s = _zeros(track)
    for big, limit in ((10.0, track.width_left(track.sample(cfg.step_m)) - half),
                       (-10.0, -(track.width_right(track.sample(cfg.step_m)) - half))):
        path = OffsetPath(track, car, np.full(len(s), big))
        np.testing.assert_allclose(path.e, limit, atol=1e-9)


def test_smoothing_keeps_a_step_in_offset_continuous(car):
    track = get_track("oval")
    n = len(_zeros(track))
    step = 2.0
    offsets = np.where(np.arange(n) < n // 2, 0.0, step)
    raw = OffsetPath(track, car, offsets, OffsetPathConfig(smoothing_m=0.0))
    smooth = OffsetPath(track, car, offsets)
    assert np.max(np.abs(np.diff(raw.e))) == pytest.approx(step)
    # Gaussian smoothing (sigma 1 m = 2 grid points): at most step / (2 sqrt(2 pi)) per point.
    jumps = np.abs(np.diff(np.append(smooth.e, smooth.e[0])))
    assert jumps.max() < 0.25 * step
    # ... and it only acts near the step (and the wrap-around step back to 0 at s = 0).
    far = np.abs(np.arange(n) - n // 2) > 20
    far &= (np.arange(n) > 20) & (np.arange(n) < n - 20)
    np.testing.assert_allclose(smooth.e[far], offsets[far], atol=1e-6)
    # Heading and curvature stay bounded through the lane change; evaluated between grid
    # points too, the path has no jump.
    s = np.linspace(smooth.s[n // 2 - 12], smooth.s[n // 2 + 12], 200)
    e, psi, kappa = _at(smooth, s).T
    assert np.max(np.abs(np.diff(e))) < 0.05
    assert np.max(np.abs(_wrap(np.diff(psi)))) < 1.5 * np.max(np.abs(kappa)) * (s[1] - s[0]) + 1e-4
    assert np.max(np.abs(kappa)) < 0.5
    # Without the smoothing the path turns by far more from one grid point to the next.
    turn = {k: np.max(np.abs(_wrap(np.diff(_at(p, p.s)[:, 1])))) for k, p in (("raw", raw), ("smooth", smooth))}
    assert turn["raw"] > 3 * turn["smooth"]


def test_speed_profile_respects_limits_and_braking(car, test0):
    track, _ = test0
    cfg = OffsetPathConfig()
    n = len(_zeros(track, cfg))
    v_limit = np.full(n, np.nan)
    v_limit[100:110] = 4.0  # a slow zone
    path = OffsetPath(track, car, np.full(n, 0.5), cfg, v_top=15.0, v_limit=v_limit)
    v = path.v
    a_grip = (car.D_f + car.D_r) / car.m
    assert np.all(v > 0) and np.all(v <= 15.0 + 1e-9)
    assert np.all(v[100:110] <= 4.0 + 1e-9)
    free = ~np.isfinite(v_limit)
    v_curve = np.sqrt(cfg.lateral_accel_fraction * a_grip / np.maximum(np.abs(path.kappa), 1e-9))
    assert np.all(v[free] <= v_curve[free] + 1e-9)
    # Forward and backward passes: consecutive speeds reachable with the accel / brake limits.
    xy = track.to_cartesian(path.s, path.e)
    seg = np.hypot(*(np.roll(xy, -1, axis=0) - xy).T)
    nxt = np.roll(v, -1)
    assert np.all(nxt**2 <= v**2 + 2 * cfg.accel_fraction * a_grip * seg + 1e-6)
    assert np.all(v**2 <= nxt**2 + 2 * cfg.brake_fraction * a_grip * seg + 1e-6)
    # It brakes before the slow zone and is back at the unlimited profile well after it.
    assert v[95] < 0.8 * OffsetPath(track, car, np.full(n, 0.5), cfg, v_top=15.0).v[95]
    assert v[95] > 4.0
    # speed_ahead: the least speed of a window.
    s0 = float(path.s[90])
    assert path.speed_ahead(s0, 0.0, 5) == pytest.approx(v[90])
    assert path.speed_ahead(s0, 10.0, 21) == pytest.approx(min(path._interp(v, s0 + 0.5 * k)
                                                             for k in range(21)))
    assert path.speed_ahead(s0, 10.0, 21) < v[90]


def test_from_raceline_follows_the_line_and_its_speeds(car, test0):
    track, raceline = test0
    path = OffsetPath.from_raceline(track, car, raceline)
    # Within the smoothing of the line's own offset table.
    assert np.max(np.abs(path.e - raceline.offset_at(path.s))) < 0.15
    rl_v = raceline_speeds(track, raceline, path.s, path.e)
    assert np.all(path.v <= rl_v + 0.01)
    assert np.median(np.abs(path.v / rl_v - 1.0)) < 0.01


def test_raceline_speeds_are_the_lines_own_speeds(test0):
    track, raceline = test0
    s_c, e_c = track.to_frenet(raceline.xy)
    v = raceline_speeds(track, raceline, np.asarray(s_c), np.asarray(e_c))
    np.testing.assert_allclose(v, raceline.vx, atol=1e-3)


def test_offsets_of_the_wrong_shape_are_rejected(car):
    track = get_track("oval")
    with pytest.raises(ConfigError, match="shape"):
        OffsetPath(track, car, np.zeros(7))


def test_smoothstep_deviation_through_knots():
    L = 200.0
    s = np.arange(0.0, L, 0.5)
    d = smoothstep_deviation(s, L, [10.0, 30.0, 50.0], [1.0, -0.5, 0.0])
    at = dict(zip(s.tolist(), d.tolist()))
    assert at[10.0] == 1.0 and at[30.0] == -0.5 and at[20.0] == pytest.approx(0.25)
    assert np.all(d[(s < 10.0) | (s >= 50.0)] == 0.0)
    seg = d[(s >= 10.0) & (s <= 30.0)]
    assert np.all(np.diff(seg) <= 0)  # monotone between knots
    # C1: flat at the knots.
    assert abs(at[10.5] - 1.0) < 0.01 and abs(at[30.5] + 0.5) < 0.01 and abs(at[49.5]) < 0.01
    # Knots across the start line wrap round the loop.
    w = smoothstep_deviation(s, L, [190.0, 210.0], [2.0, 0.0])
    ww = dict(zip(s.tolist(), w.tolist()))
    assert ww[190.0] == 2.0 and ww[0.0] == pytest.approx(1.0) and ww[10.0] == 0.0
    assert np.all(w[(s > 10.0) & (s < 190.0)] == 0.0)
    assert np.all(smoothstep_deviation(s, L, [10.0], [1.0]) == 0.0)


# -------------------------------------------------------------------------------------- Recovery


def _run(rec, speeds, heading_error=0.3, dt=0.02):
    """Feed ``speeds`` (one per step) to ``rec``; the actions (None or (throttle, steer))."""
    return [rec.action(k * dt, float(v), heading_error) for k, v in enumerate(speeds)]


def test_recovery_does_nothing_while_driving_or_during_the_start():
    rec = Recovery()
    assert all(a is None for a in _run(rec, np.full(1000, 8.0)))  # 20 s of normal driving
    assert rec.count == 0
    rec = Recovery()
    grace = int(rec.config.grace_s / 0.02)
    assert all(a is None for a in _run(rec, np.zeros(grace)))  # standing start
    rec = Recovery(RecoveryConfig(enabled=False))
    assert all(a is None for a in _run(rec, np.zeros(500)))
    rec = Recovery()
    assert all(a is None for a in _run(rec, np.full(500, -3.0)))  # reversing fast is moving
    assert rec.count == 0


@pytest.mark.parametrize("heading_error, steer", [(0.4, 1.0), (-1.2, -1.0)])
def test_recovery_reverses_when_stuck_then_hands_back(heading_error, steer):
    cfg = RecoveryConfig()
    rec = Recovery(cfg)
    dt = 0.02
    # Still for 6 s: one reverse manoeuvre starts stuck_time_s after the grace period.
    acts = _run(rec, np.zeros(300), heading_error=heading_error)
    on = [k for k, a in enumerate(acts) if a is not None]
    t_on = on[0] * dt
    assert t_on == pytest.approx(cfg.grace_s + cfg.stuck_time_s, abs=2 * dt)
    assert acts[on[0]] == (cfg.reverse_throttle, steer)
    first = [k for k in on if k * dt < t_on + cfg.reverse_time_s]
    assert len(first) == pytest.approx(cfg.reverse_time_s / dt, abs=1)
    assert first == list(range(on[0], on[0] + len(first)))  # one unbroken manoeuvre
    # Still stuck after it, never having driven forwards: the rear is against something, so
    # the next try, after another stuck_time_s, goes forwards at the opposite lock ...
    k2 = on[len(first)]
    assert k2 * dt == pytest.approx(t_on + cfg.reverse_time_s + cfg.stuck_time_s, abs=2 * dt)
    assert acts[k2] == (cfg.forward_throttle, -steer)
    second = [k for k in on if k2 <= k < k2 + round(cfg.forward_time_s / dt)]
    assert all(acts[k] == (cfg.forward_throttle, -steer) for k in second)
    # ... and the one after that reverses again
    k3 = next(k for k in on if k >= k2 + round(cfg.forward_time_s / dt))
    assert acts[k3] == (cfg.reverse_throttle, steer) and rec.count == 3
    # with forward_after_reverse off every try reverses
    rec = Recovery(dataclasses.replace(cfg, forward_after_reverse=False))
    assert {a for a in _run(rec, np.zeros(300), heading_error=heading_error) if a is not None} == {
        (cfg.reverse_throttle, steer)}
    # a car that drove forwards between two tries reverses both times
    rec = Recovery(cfg)
    n_stuck = int((cfg.grace_s + cfg.stuck_time_s) / dt) + 2
    n_rev = int(cfg.reverse_time_s / dt)
    speeds = np.r_[np.zeros(n_stuck), np.full(n_rev, -1.0), np.full(20, 3.0), np.zeros(60)]
    tries = [a for a in _run(rec, speeds, heading_error=heading_error) if a is not None]
    assert rec.count == 2 and set(tries) == {(cfg.reverse_throttle, steer)}

    # Free after one manoeuvre: the controller drives again.
    rec = Recovery(cfg)
    n_stuck = int((cfg.grace_s + cfg.stuck_time_s) / dt) + 2
    speeds = np.r_[np.zeros(n_stuck), np.full(int(cfg.reverse_time_s / dt), -1.5), np.full(200, 5.0)]
    acts = _run(rec, speeds, heading_error=heading_error)
    assert rec.count == 1
    assert all(a is None for a in acts[n_stuck + int(cfg.reverse_time_s / dt) + 1:])


@pytest.fixture(scope="module")
def world0(test0):
    from mjrace.sim.world import World

    track, _ = test0
    world = World(track, cars=["h2h"], control_dt=0.02)
    yield world
    world.close()


@pytest.mark.parametrize("enabled", [True, False])
def test_recovery_frees_an_lqr_car_facing_a_wall(enabled, car, test0, world0):
    track, raceline = test0
    agent = LQRAgent(recovery=RecoveryConfig(enabled=enabled))
    agent.reset(AgentContext(track=track, car=world0.cars[0], raceline=raceline, n_cars=1), seed=0)
    s0 = 20.0
    p = track.to_cartesian(s0, float(track.width_left(s0)) - 0.7)
    world0.reset(poses=[(p[0], p[1], float(track.heading(s0)) + math.radians(85), 0.0)])
    s_prev, progress, throttle, touching, vx = s0, 0.0, [], [], []
    dt = world0.control_dt
    for k in range(int(6.0 / dt)):
        a = np.asarray(agent.act(AgentObservation(states=world0.car_states(), time=k * dt)))
        throttle.append(a[0])
        world0.step(a[None])
        touching.append(wall_contact(world0))
        vx.append(world0.car_states()[0][3])
        s, _ = track.to_frenet(world0.car_states()[0][:2], s_hint=s_prev)
        progress += float(track.progress_delta(s, s_prev))
        s_prev = float(s)
    throttle, touching, vx = np.array(throttle), np.array(touching), np.array(vx)
    assert touching[: int(1.0 / dt)].any()  # it does drive into the wall
    if enabled:
        assert agent.recovery.count >= 1
        k_rev = int(np.argmax(throttle < 0))
        cfg = agent.recovery.config
        assert k_rev * dt == pytest.approx(cfg.grace_s + cfg.stuck_time_s, abs=0.3)
        assert touching[k_rev - 5 : k_rev].all()  # reversing from the wall ...
        after = touching[k_rev:]
        free = np.flatnonzero(~after)
        assert len(free) and not after[free[0] : free[0] + int(0.5 / dt)].any()  # ... gets free
        assert vx[k_rev:].min() < -0.5 and vx[-int(3.0 / dt):].max() > 3.0  # back, then forward
        assert progress > 5.0
    else:
        assert throttle.min() >= 0 and progress < 2.0  # pushes on against the wall
        assert touching[-int(1.0 / dt):].all()


# -------------------------------------------------------------------------------------- mcts-lqr


def test_mcts_lqr_laps_test_track_alone_without_wall_contact(test0, world0):
    track, raceline = test0
    agent = make_agent("mcts-lqr")
    assert isinstance(agent, HierarchicalAgent)
    agent.reset(AgentContext(track=track, car=world0.cars[0], raceline=raceline, n_cars=1), seed=0)
    p = track.to_cartesian(0.0, float(raceline.offset_at(0.0)))  # standing start on the line
    world0.reset(poses=[(p[0], p[1], float(track.heading(0.0)), 0.0)])
    dt = world0.control_dt
    s_prev, progress, contacts, lap = 0.0, 0.0, 0, None
    for k in range(int(20.0 / dt)):
        a = agent.act(AgentObservation(states=world0.car_states(), time=k * dt))
        world0.step(np.asarray(a)[None])
        contacts += wall_contact(world0)
        s, _ = track.to_frenet(world0.car_states()[0][:2], s_hint=s_prev)
        progress += float(track.progress_delta(s, s_prev))
        s_prev = float(s)
        if progress >= track.length:
            lap = (k + 1) * dt
            break
    assert lap is not None, f"no lap in 20 s (progress {progress:.0f} of {track.length:.0f} m)"
    assert contacts == 0
    # Standing start, alone: the racing line's lap time plus the start.
    assert lap < 1.2 * raceline.lap_time
    assert agent.illegal_lane_changes == 0


@pytest.mark.parametrize("s_ego", [0.0, 100.0])
def test_mcts_lqr_plans_around_a_near_rival_and_keeps_the_line_otherwise(s_ego, car, test0):
    track, raceline = test0
    seen = []
    for gap, near in ((10.0, True), (60.0, False)):
        agent = make_agent("mcts-lqr")
        agent.reset(AgentContext(track=track, car=car, raceline=raceline, n_cars=2), seed=0)
        tracker_act = agent.tracker.act
        agent.tracker.act = lambda ob, f=tracker_act: (seen.append(ob), f(ob))[1]
        s_r = s_ego + gap
        states = np.array([car_state(track, s_ego, float(raceline.offset_at(s_ego)), 10.0),
                           car_state(track, s_r, float(raceline.offset_at(s_r)), 3.0)])
        states[0, 2] = agent._raceline_path.at(s_ego)[1]  # on the line, heading along it
        action = np.asarray(agent.act(AgentObservation(states=states, index=0, time=2.0)))
        assert action.shape == (2,) and np.all(np.abs(action) <= 1.0)
        path = agent._path
        assert isinstance(path, OffsetPath)
        # The tracker gets the plan as a path, or None (the racing line's own geometry).
        assert seen[-1].path is (None if path is agent._raceline_path else path)
        # Inside the track with the car's margin.
        half = 0.5 * car.width + path.config.edge_margin_m
        assert np.all(path.e <= track.width_left(path.s) - half + 1e-6)
        assert np.all(path.e >= -(track.width_right(path.s) - half) - 1e-6)
        # Over the next 50 m: the plan leaves the racing line for a rival 10 m ahead, and
        # keeps to it when the rival is out of range.
        ahead = (path.s - s_ego) % track.length < 50.0
        off_line = np.max(np.abs(path.e - agent._raceline_path.e)[ahead])
        if near:
            assert off_line > 0.5
        else:
            assert off_line < 0.05


@pytest.mark.parametrize("rival_dt, beside", [(5.0, False), (0.0, True)])
def test_mcts_lqr_keeps_the_racing_line_unless_the_rival_is_beside(rival_dt, beside, car, test0):
    # A plan in the racing line's lanes with a rival in it: where the rival passes the
    # planned checkpoints 5 s later the path is the racing line itself; where it is predicted
    # beside (same time, the next lane) the path keeps to the lane centres, a staircase around
    # the line (the old rule everywhere a rival was in the plan: on a wide circuit it held
    # mcts-lqr at 12-15 m/s).
    from mjrace.planner.high_level import Plan
    from mjrace.planner.state import PlayerState

    track, raceline = test0
    agent = make_agent("mcts-lqr")
    agent.reset(AgentContext(track=track, car=car, raceline=raceline, n_cars=2), seed=0)
    s0 = 100.0
    states = np.array([car_state(track, s0, float(raceline.offset_at(s0)), 10.0),
                       car_state(track, s0 - 40.0, 0.0, 10.0)])
    states[0, 2] = agent._raceline_path.at(s0)[1]
    agent.act(AgentObservation(states=states, index=0, time=2.0))  # the agent's car place
    g = agent.planner.game
    k0 = int(np.searchsorted(g.checkpoint_s, s0, side="right")) - 1
    b = g.speed_bin(10.0)
    ego = [PlayerState(k, int(g.optimal_lane[k % g.K]), b, float(k - k0)) for k in range(k0, k0 + 8)]
    opp = [PlayerState(st.k, min(st.lane + 1, g.L - 1) if st.lane < g.L - 1 else st.lane - 1, b,
                       st.time + rival_dt) for st in ego]
    plan = Plan(ego=ego, opponent=opp, targets=np.zeros((len(ego) - 1, 2)), search=None)
    path = agent._plan_path(plan, 10.0)
    s_knots = np.array([float(g.S(st.k)) for st in ego[2:-1]])
    dev = np.abs(np.interp(s_knots, path.s, path.e) - np.interp(s_knots, agent._raceline_path.s,
                                                                 agent._raceline_path.e))
    if beside:
        lane_gap = np.abs(np.array([g.lane_offsets[st.k % g.K, st.lane] for st in ego[2:-1]])
                          - raceline.offset_at(s_knots))
        assert dev.max() > 0.05 and lane_gap.max() > 0.05
    else:
        assert path is agent._raceline_path or dev.max() < 1e-6


def _plan(bins_ego, opponent=True):
    from mjrace.planner.high_level import Plan
    from mjrace.planner.state import PlayerState

    ego = [PlayerState(k, 2, b, float(k)) for k, b in enumerate(bins_ego)]
    opp = [PlayerState(k, 0, 3, float(k) + 5.0) for k in range(len(bins_ego))] if opponent else []
    return Plan(ego=ego, opponent=opp, targets=np.zeros((len(ego) - 1, 2)), search=None)


@pytest.mark.parametrize("mode, bins, capped", [
    ("slowdown", [5, 5, 6], False),  # keeps its bin: the game cannot say "faster within it"
    ("slowdown", [5, 6, 6], False),
    ("slowdown", [5, 3, 3], True),   # asks the car to slow down: the bin's top caps it
    ("always", [5, 5, 6], True),
    ("never", [5, 3, 3], False),
])
def test_plan_speed_cap_modes(mode, bins, capped, car, test0):
    track, raceline = test0
    agent = make_agent("mcts-lqr", plan_speed_cap=mode)
    agent.reset(AgentContext(track=track, car=car, raceline=raceline, n_cars=2), seed=0)
    cap = agent._speed_cap(_plan(bins))
    g = agent.planner.game
    if capped:
        assert cap == pytest.approx(float(g.bin_hi[bins[1]]))
    else:
        assert math.isnan(cap)
    assert math.isnan(agent._speed_cap(_plan(bins, opponent=False)))  # alone: never capped


def test_plan_speed_cap_rejects_an_unknown_mode_and_beside_a_negative_reach():
    with pytest.raises(ConfigError, match="plan_speed_cap"):
        make_agent("mcts-lqr", plan_speed_cap="sometimes")
    with pytest.raises(ConfigError, match="rival_beside_lengths"):
        make_agent("mcts-lqr", rival_beside_lengths=-1.0)
    with pytest.raises(ConfigError, match="rival_lanes_beside"):
        make_agent("mcts-lqr", rival_lanes_beside=-1)
