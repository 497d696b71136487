"""LQR tracker: laps in the World without wall contact, lane tracking, gains, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import car_state

from mjrace.agents import make_agent
from mjrace.control.agent import AgentContext, AgentObservation
from mjrace.control.lqr import GainSchedule, LQRAgent, LQRConfig, discretise, error_model
from mjrace.errors import ConfigError
from mjrace.vehicle import load_car


def drive(world, track, agent, context, seconds: float, target=None, laps: int = 2):
    """Run ``agent`` from a standing start at s = 0; lap times, wall-contact steps, e history."""
    walls, chassis = set(world.wall_geom_ids.tolist()), set(world.chassis_geom_ids.tolist())
    agent.reset(context, seed=0)
    p = track.to_cartesian(0.0, 0.0)
    world.reset(poses=[(p[0], p[1], float(track.heading(0.0)), 0.0)])
    s_prev, progress, contacts, lap_times, t_lap0, es = 0.0, 0.0, 0, [], 0.0, []
    dt = world.control_dt
    for k in range(int(seconds / dt)):
        obs = AgentObservation(states=world.car_states(), time=k * dt, target=target)
        world.step(np.asarray(agent.act(obs))[None])
        d = world.data
        for c in d.contact[: d.ncon]:
            g1, g2 = int(c.geom[0]), int(c.geom[1])
            contacts += (g1 in walls and g2 in chassis) or (g2 in walls and g1 in chassis)
        s, e = track.to_frenet(world.car_states()[0][:2], s_hint=s_prev)
        progress += float(track.progress_delta(s, s_prev))
        s_prev = float(s)
        es.append(float(e))
        if progress >= track.length * (len(lap_times) + 1):
            lap_times.append((k + 1) * dt - t_lap0)
            t_lap0 = (k + 1) * dt
            if len(lap_times) >= laps:
                break
    return lap_times, contacts, np.array(es)


@pytest.fixture(scope="module")
def setup():
    from mjrace.raceline import compute_raceline
    from mjrace.sim.world import World
    from mjrace.tracks.registry import get_track

    track = get_track("test-0")
    world = World(track, cars=["h2h"], control_dt=0.02)
    raceline = compute_raceline(track, car=world.cars[0])
    yield track, world, raceline
    world.close()


def test_lqr_laps_test_track_without_wall_contact(setup):
    track, world, raceline = setup
    ctx = AgentContext(track=track, car=world.cars[0], raceline=raceline, n_cars=1)
    laps, contacts, _ = drive(world, track, make_agent("lqr"), ctx, seconds=40.0)
    assert len(laps) == 2, laps
    assert contacts == 0
    # The flying lap is close to the racing line's predicted lap time.
    assert laps[1] < 1.1 * raceline.lap_time


def test_lqr_follows_planner_lane(setup):
    track, world, _ = setup
    ctx = AgentContext(track=track, car=world.cars[0], raceline=None, n_cars=1)
    lane = 1.5
    _, contacts, es = drive(
        world, track, LQRAgent(), ctx, seconds=12.0, target=np.array([lane, 8.0]), laps=1
    )
    assert contacts == 0
    settled = es[len(es) // 3 :]
    assert np.mean(np.abs(settled - lane)) < 0.35
    assert np.max(np.abs(settled - lane)) < 1.2


def test_gains_stabilise_the_error_model():
    car = load_car("h2h")
    cfg = LQRConfig()
    gs = GainSchedule(car, cfg, 0.02)
    for v in (3.0, 10.0, 19.0):
        A, B, _ = error_model(car, v, cfg)
        Ad, Bd = discretise(A, B, 0.02)
        K, _, _ = gs.at(v)
        rho = max(abs(np.linalg.eigvals(Ad - np.outer(Bd, K))))
        assert rho < 1.0
    # Steady-state steering in a left turn is positive and about the kinematic L * kappa at low
    # speed (understeer adds to it as speed grows for this neutral-steer car it stays close).
    _, d_per_k, _ = gs.at(3.0)
    assert d_per_k == pytest.approx(car.l_f + car.l_r, rel=0.2)


def test_bad_lqr_settings_are_rejected():
    with pytest.raises(ConfigError):
        LQRConfig(r_delta=0.0)
    with pytest.raises(ConfigError):
        LQRAgent(not_a_field=1.0)
    with pytest.raises(ConfigError):
        LQRAgent().act(AgentObservation(states=np.zeros((1, 6))))


def test_reference_fast_paths_equal_the_vectorised_ones(setup):
    """ReferencePath's scalar projection and profile table give the track's and racing line's
    own answers (the control loop uses the fast paths, these the reference implementations)."""
    from mjrace.control.reference import ReferencePath

    track, world, raceline = setup
    car = world.cars[0]
    for rl, path in ((raceline, raceline.path), (None, track)):
        ref = ReferencePath(track, car, rl)
        rng = np.random.default_rng(1)
        s_true = np.sort(rng.uniform(0, path.length, 40))
        if rl is None:  # the centerline profile, periodic, as the fallback builds it
            s_p, v_p = ref._profile
            expect_v = np.interp(s_true % path.length, s_p, v_p, period=path.length)
        else:
            expect_v = raceline.speed(s_true)
        assert np.allclose([ref.speed(s) for s in s_true], expect_v)
        assert ref.speed(s_true[0] + 3 * path.length) == pytest.approx(expect_v[0])
        for s in s_true[:5]:
            pts = s + np.linspace(0.0, 12.0, 7)
            got = ref.min_speed_ahead(s, 12.0, 7)
            assert got == pytest.approx(min(ref.speed(p) for p in pts))
        # drive round the path 0.4 m off it in 0.5 m steps (faster than any car per control
        # step): the hinted projection equals the global search
        s_walk = np.arange(0.0, path.length, 0.5)
        xy = path.to_cartesian(s_walk, np.full_like(s_walk, 0.4))
        ref.reset()
        for p in xy:
            got_s, got_e = ref.project_path(p) if rl is not None else ref.project_center(p)
            want_s, want_e = path.to_frenet(p)
            assert got_s == pytest.approx(float(want_s), abs=1e-6) and got_e == pytest.approx(0.4, abs=1e-6)


def test_rear_slip_guard_brakes_only_near_the_rear_peak():
    """The guard leaves the throttle alone below its fraction of the rear's peak slip, caps it in
    between and asks for the configured brake at the peak; slow cars are not guarded."""
    import math

    from mjrace.control.speed_control import RearSlipGuard
    from mjrace.vehicle import load_car

    car = load_car("formula")
    g = RearSlipGuard(car, guard=0.8, brake=0.5, min_speed=5.0)
    vx = 28.0

    def vy_for(ratio: float) -> float:  # rear slip = ratio * peak, with no yaw rate
        return -vx * math.tan(ratio * g.alpha_peak)

    assert g.cap(0.9, vx, vy_for(0.5), 0.0) == 0.9
    mid = g.cap(0.9, vx, vy_for(0.9), 0.0)
    assert -0.5 < mid < 0.9  # capped between full throttle and the brake
    assert g.cap(0.9, vx, vy_for(1.0), 0.0) == pytest.approx(-0.5)
    assert g.cap(0.9, vx, vy_for(1.5), 0.0) == pytest.approx(-0.5)   # beyond the peak: full brake
    assert g.cap(-1.0, vx, vy_for(1.0), 0.0) == -1.0                  # never less braking
    assert g.cap(0.9, 3.0, vy_for(1.0) * 3.0 / vx, 0.0) == 0.9        # below min_speed
    assert RearSlipGuard(car, guard=0.0, brake=0.5, min_speed=5.0).cap(0.9, vx, vy_for(1.0), 0.0) == 0.9
    with pytest.raises(ConfigError):
        RearSlipGuard(car, guard=1.0, brake=0.5, min_speed=5.0)


def test_stale_projection_hint_is_not_used_after_a_switch_of_reference():
    """A tracker that followed the racing line for a while and then takes up a plan path (the
    centerline projection) must project afresh: a hint from many steps ago walked only 15 m per
    call and gave garbage errors (47 m off) for four control steps."""
    from mjrace.control.offset_path import OffsetPath
    from mjrace.control.reference import ReferencePath
    from mjrace.raceline import compute_raceline
    from mjrace.tracks.registry import get_track

    track = get_track("test-0")
    car = load_car("h2h")
    line = compute_raceline(track, car=car)
    path = OffsetPath.from_raceline(track, car, line)
    ref = ReferencePath(track, car, line)
    far = track.to_cartesian(np.array(5.0), np.array(0.0))
    ref.errors(np.array([*far, float(track.heading(np.array(5.0))), 10.0, 0.0, 0.0]), path=path)
    for s in np.arange(10.0, 120.0, 5.0):  # on the racing line: only the path hint moves
        xy = line.path.xy(np.array(s))
        ref.errors(np.array([*xy, float(line.path.heading(np.array(s))), 10.0, 0.0, 0.0]))
    s_now = 120.0
    xy = track.to_cartesian(np.array(s_now), np.array(0.5))
    state = np.array([*xy, float(track.heading(np.array(s_now))), 10.0, 0.0, 0.0])
    got = ref.errors(state, path=path)
    fresh = ReferencePath(track, car, line).errors(state, path=path)
    assert got.s == pytest.approx(fresh.s, abs=1e-6) and got.s == pytest.approx(s_now, abs=0.05)
    assert got.e1 == pytest.approx(fresh.e1, abs=1e-9)


def test_car_following_caps_the_speed_behind_a_slower_car_in_the_own_lane():
    from mjrace.control.speed_control import CarFollowing

    car = load_car("h2h")
    f = CarFollowing(car, time_headway_s=0.3, gap_lengths=2.0, min_gap_lengths=1.2,
                     range_lengths=6.0, lateral_widths=1.2)
    L = float(car.length)
    me = [0.0, 0.0, 0.0, 15.0, 0.0, 0.0]

    def lead(ahead: float, side: float = 0.0, v: float = 10.0) -> list[float]:
        return [ahead, side, 0.0, v, 0.0, 0.0]

    assert f.cap(15.0, [me, lead(20 * L)], 0) == 15.0                # far ahead: free
    assert f.cap(15.0, [me, lead(1.5 * L, side=3.0)], 0) == 15.0     # beside, another lane
    assert f.cap(15.0, [me, lead(-1.5 * L)], 0) == 15.0              # behind
    close = f.cap(15.0, [me, lead(1.6 * L)], 0)
    assert 0.0 < close < 10.0                                        # closing in: below the leader
    assert f.cap(15.0, [me, lead(1.1 * L)], 0) == 0.0                # too close: stop
    assert f.cap(15.0, [lead(1.6 * L), me], 1) == close              # any index
    off = CarFollowing(car, time_headway_s=0.0, gap_lengths=2.0, min_gap_lengths=1.2,
                       range_lengths=6.0, lateral_widths=1.2)
    assert off.cap(15.0, [me, lead(1.1 * L)], 0) == 15.0
    with pytest.raises(ConfigError):
        CarFollowing(car, 0.3, gap_lengths=1.0, min_gap_lengths=1.2, range_lengths=6.0, lateral_widths=1.2)


def test_car_following_brakes_in_time_for_a_much_slower_car():
    """With a braking deceleration the speed request is never above the speed from which
    braking at it reaches the leader's speed by the desired gap; without one (the linear band
    only) a car 20 m behind a leader 10 m/s slower is not capped at all."""
    from mjrace.control.speed_control import CarFollowing

    car = load_car("h2h")
    L = float(car.length)
    args = dict(time_headway_s=0.3, gap_lengths=2.0, min_gap_lengths=1.2, range_lengths=6.0, lateral_widths=1.2)
    me = [0.0, 0.0, 0.0, 16.0, 0.0, 0.0]
    leader = [20.0, 0.0, 0.0, 6.0, 0.0, 0.0]
    assert CarFollowing(car, **args).cap(16.0, [me, leader], 0) == 16.0
    a = 5.0
    braking = CarFollowing(car, **args, brake_decel=a)
    want = 2.0 * L + 0.3 * 6.0
    assert braking.cap(16.0, [me, leader], 0) == pytest.approx(math.sqrt(6.0**2 + 2 * a * (20.0 - want)))
    # the request brakes the car onto the leader's speed at the gap: simulate the approach
    x, v, t = 0.0, 16.0, 0.0
    while t < 8.0:
        lead_x = 20.0 + 6.0 * t
        v = max(min(v, braking.cap(16.0, [[x, 0, 0, v, 0, 0], [lead_x, 0, 0, 6.0, 0, 0]], 0)), v - a * 0.02)
        x += v * 0.02
        t += 0.02
        assert lead_x - x > 1.2 * L  # never closer than the minimum gap
    with pytest.raises(ConfigError):
        CarFollowing(car, **args, brake_decel=0.0)


def test_car_following_sees_a_leader_on_the_path_ahead_beside_the_own_heading():
    """A car converging onto its reference (the racing line) from 0.8 m beside it, where a slower
    car drives: in the own body frame the leader is beside (0.8 m > 1.2 widths), but it is on the
    path ahead, so the speed request is capped; a leader off the path, or one alongside (less than
    a car length ahead), is not followed."""
    from mjrace.control.speed_control import CarFollowing
    from mjrace.tracks import get_track

    car, track = load_car("h2h"), get_track("oval")
    f = CarFollowing(car, time_headway_s=0.3, gap_lengths=2.0, min_gap_lengths=1.2,
                     range_lengths=6.0, lateral_widths=1.2)
    L = float(car.length)

    def at(s: float, e: float, v: float) -> list[float]:
        return car_state(track, s, e, v)

    me, leader = at(5.0, -0.8, 15.0), at(5.0 + 1.6 * L, 0.0, 10.0)
    on_line = lambda s: np.zeros(np.shape(s))  # noqa: E731  (the reference: e = 0)
    beside_line = lambda s: np.full(np.shape(s), -0.8)  # noqa: E731  (the own lane)
    assert f.cap(15.0, [me, leader], 0) == 15.0  # body frame only: beside, not followed
    capped = f.cap(15.0, [me, leader], 0, track, on_line)
    assert 0.0 < capped < 10.0
    assert f.cap(15.0, [me, leader], 0, track, beside_line) == 15.0  # off the own path
    alongside = at(5.0 + 0.5 * L, 0.0, 10.0)
    assert f.cap(15.0, [me, alongside], 0, track, on_line) == 15.0
    # the same on the next calls (the rival's projection kept as a hint)
    assert f.cap(15.0, [me, leader], 0, track, on_line) == capped


def test_car_following_lets_a_racing_leader_go_and_brakes_for_a_slow_one():
    """A leader 30 m ahead along the oval, through a bend: the braking distance to its speed is
    kept only when it drives (along the track) slower than ``racing_fraction`` of the
    reference's speed where it is; a racing leader is followed by the gap band alone."""
    from mjrace.control.speed_control import CarFollowing
    from mjrace.tracks import get_track

    car, track = load_car("h2h"), get_track("oval")
    a = 2.0
    args = dict(time_headway_s=0.3, gap_lengths=2.0, min_gap_lengths=1.2, range_lengths=6.0,
                lateral_widths=1.2, brake_decel=a)
    L = float(car.length)

    def at(s: float, v: float) -> list[float]:
        return car_state(track, s, 0.0, v)

    s0, ds, v_lead = 40.0, 30.0, 8.0
    me, leader = at(s0, 15.0), at(s0 + ds, v_lead)
    on_line = lambda s: np.zeros(np.shape(s))  # noqa: E731
    dpsi = float(track.heading(np.array(s0 + ds)) - track.heading(np.array(s0)))
    assert abs(math.cos(dpsi)) < 0.8  # a real bend between the cars
    plain = CarFollowing(car, **args).cap(15.0, [me, leader], 0, track, on_line)
    assert plain < 12.0  # braking distance to its speed along the own heading
    racing = CarFollowing(car, **args, racing_fraction=0.9)
    # without a reference speed: as before
    assert racing.cap(15.0, [me, leader], 0, track, on_line) == pytest.approx(plain)
    # at the reference's own speed where it is: racing, not braked for
    assert racing.cap(15.0, [me, leader], 0, track, on_line, lambda s: v_lead) == 15.0
    # at half of it: slow, braked for as before
    assert racing.cap(15.0, [me, leader], 0, track, on_line, lambda s: 2 * v_lead) == pytest.approx(plain)
    # close behind a racing leader the gap band still applies
    fresh = CarFollowing(car, **args, racing_fraction=0.9)  # (no projection hint from 30 m on)
    near = at(s0 + 1.6 * L, v_lead)
    assert fresh.cap(15.0, [me, near], 0, track, on_line, lambda s: v_lead) < v_lead
    with pytest.raises(ConfigError, match="follow_racing_fraction"):
        LQRConfig(follow_racing_fraction=0.0)
