"""The path from the start grid onto the racing line (mjrace.control.grid_merge), shared by the
LQR and pure pursuit: its geometry, the lane hold beside a rival, and the start it fixes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mjrace.control.grid_merge import GridMerge, GridMergeConfig
from mjrace.control.lqr import LQRAgent, LQRConfig
from mjrace.control.offset_path import merge_length, merge_path, smoothstep_deviation
from mjrace.control.pure_pursuit import PurePursuitAgent, PurePursuitConfig
from mjrace.control.reference import ReferencePath
from mjrace.errors import ConfigError
from mjrace.eval.race_runner import RaceSetup, agent_actions, prepare_race
from mjrace.tracks.sets import track_set


@pytest.fixture(scope="module")
def far_line_track(tmp_path_factory):
    """A generated track whose racing line at the start runs 2.65 m right of the centerline,
    4.15 m from the grid's left slot (the start that sent lqr into the wall)."""
    return track_set("generated:1:seed=2001")[0].race_arg(tmp_path_factory.mktemp("tracks"))


@pytest.mark.parametrize("d0", [0.05, 0.8, 4.15])
def test_merge_length_keeps_the_slope_and_the_bend(d0):
    slope, radius = 0.25, 6.0
    length = merge_length(d0, slope, radius)
    s = np.linspace(0.0, 200.0, 40001)
    dev = smoothstep_deviation(s, 200.0, [10.0, 10.0 + length], [d0, 0.0])
    ds = s[1] - s[0]
    assert np.max(np.abs(np.gradient(dev, ds)[s > 10.0 + ds])) <= slope * 1.001
    blend = (s > 10.0 + 2 * ds) & (s < 10.0 + length - 2 * ds)  # the bend jumps at the ends
    assert np.max(np.abs(np.gradient(np.gradient(dev, ds), ds)[blend])) <= 1.0 / radius * 1.01
    # at speed the sideways acceleration of the bend is bounded too
    fast = merge_length(d0, slope, radius, speed=20.0, lateral_accel=2.0)
    assert 6.0 * d0 * 20.0**2 / fast**2 <= 2.0 * 1.0001 and fast >= length
    # the length is the shortest that keeps both: one of them is reached
    assert math.isclose(length, max(1.5 * d0 / slope, math.sqrt(6 * d0 * radius)))
    with pytest.raises(ConfigError):
        merge_length(d0, 0.0, radius)


def test_lead_in_holds_the_first_value_behind_the_first_knot():
    s = np.arange(0.0, 100.0, 0.5)
    dev = smoothstep_deviation(s, 100.0, [50.0, 70.0], [2.0, 0.0], lead_in=5.0)
    assert np.all(dev[(s >= 45.0) & (s <= 50.0)] == 2.0)
    assert np.all(dev[s < 45.0] == 0.0) and np.all(dev[s >= 70.0] == 0.0)
    # without it the deviation steps from 0 to 2 at the first knot
    assert smoothstep_deviation(s, 100.0, [50.0, 70.0], [2.0, 0.0])[s == 49.5][0] == 0.0


def _start(track_arg, agent, side, seconds=2.5, window_s=1.5):
    """Drive ``agent`` alone from a grid slot; returns the largest heading error to the track
    (rad) and the largest overshoot beyond the racing line (m) over the first ``window_s``
    seconds (the merge), and the wall contacts over ``seconds``."""
    core, agents = prepare_race(RaceSetup(track=track_arg, car="h2h", agents=("lqr",), laps=1,
                                          seed=0, start_side=side), agents=[agent])
    tk, rl = core.track, core.raceline
    acts = np.zeros((1, 2))
    s0, e0 = tk.to_frenet(core.world.car_states()[0][:2])
    side0 = np.sign(float(e0) - float(rl.offset_at(float(s0))))
    worst_heading, overshoot = 0.0, 0.0
    while core.race.time < seconds:
        agent_actions(core, agents, acts)
        core.step(acts)
        st = core.world.car_states()[0]
        s, e = tk.project_near(float(st[0]), float(st[1]), core.race.records[0].progress % tk.length)
        heading = (float(st[2]) - float(tk.heading(s)) + math.pi) % (2 * math.pi) - math.pi
        if core.race.time <= window_s:
            worst_heading = max(worst_heading, abs(heading))
            overshoot = max(overshoot, -side0 * (e - float(rl.offset_at(s))))
    return worst_heading, overshoot, core.race.records[0].wall_collisions


@pytest.mark.parametrize("make", [
    lambda on: LQRAgent(LQRConfig(merge=GridMergeConfig(enabled=on))),
    lambda on: PurePursuitAgent(PurePursuitConfig(merge=GridMergeConfig(enabled=on))),
], ids=["lqr", "pure-pursuit"])
def test_trackers_merge_from_the_far_grid_slot_without_overshooting(far_line_track, make):
    heading, overshoot, walls = _start(far_line_track, make(True), "left")
    assert heading < 0.45 and overshoot < 0.1 and walls == 0, (heading, overshoot, walls)
    # steering for the line at once reaches it at a steep angle (the test can tell)
    heading_off, _, _ = _start(far_line_track, make(False), "left", seconds=1.5)
    assert heading_off > 0.9, heading_off


def _ref(track_arg):
    core, _ = prepare_race(RaceSetup(track=track_arg, car="h2h", agents=("lqr", "lqr"), laps=1, seed=0,
                                     start_side="left"))
    return core, ReferencePath(core.track, core.car, core.raceline)


def test_merge_holds_the_lane_while_a_rival_is_alongside_on_the_merge_side(far_line_track):
    core, ref = _ref(far_line_track)
    states = core.world.car_states().copy()  # car 0 on the left slot, car 1 on the right, level
    merge = GridMerge(GridMergeConfig())
    path, hold = merge.step(ref, core.car, states, 0, None)
    # the line is to the right, where car 1 is: hold the slot's lane
    s, e = core.track.to_frenet(states[0][:2])
    assert path is None and hold == pytest.approx(float(e), abs=1e-9)
    # car 1 pulls clear ahead: merge from where the car is, on a path that starts at the car
    states[1, :2] = core.track.to_cartesian(float(s) + 10.0, -1.5)
    path, hold = merge.step(ref, core.car, states, 0, None)
    assert hold is None and path is not None
    assert path.at(float(s))[0] == pytest.approx(float(e), abs=0.02)
    # a planner's lane ends the merge for good
    assert merge.step(ref, core.car, states, 0, np.array([0.5, math.nan])) == (None, None)
    assert merge.step(ref, core.car, states, 0, None) == (None, None)


def test_a_rival_on_the_far_side_does_not_hold_the_merge(far_line_track):
    core, ref = _ref(far_line_track)
    states = core.world.car_states().copy()
    merge = GridMerge(GridMergeConfig())
    path, hold = merge.step(ref, core.car, states, 1, None)  # car 1, right slot: line on its side
    assert hold is None and path is not None


def test_merge_path_starts_at_the_car_and_ends_on_the_line(far_line_track):
    core, ref = _ref(far_line_track)
    tk, rl = core.track, core.raceline
    s0, e0 = 3.0, 1.5  # the grid's left slot, 4.15 m from the line
    length = 20.0
    p = merge_path(tk, core.car, rl, s0, e0 - float(rl.offset_at(s0)), length)
    for s in (s0 - 2.0, s0):  # along the lane the car stands in, heading along it
        assert p.at(s)[0] == pytest.approx(e0, abs=0.03)
        assert p.at(s)[1] == pytest.approx(float(tk.heading(s)), abs=0.03)
    for s in (s0 + length + 5.0, s0 + 0.5 * tk.length):
        assert p.at(s)[0] == pytest.approx(float(rl.offset_at(s)), abs=0.02)


def test_bad_merge_settings_are_rejected():
    for bad in ({"slope": 0.0}, {"radius_turning_radii": -1.0}, {"max_track_fraction": 0.6},
                {"clear_widths": -1.0}):
        with pytest.raises(ConfigError):
            GridMergeConfig(**bad)


def test_a_profile_started_at_the_car_is_not_capped_from_behind():
    from mjrace.control.reference import accel_brake_passes

    limit = np.full(200, 20.0)
    limit[95] = 5.0  # a tight bend 5 samples behind the car at sample 100
    periodic = accel_brake_passes(limit, 1.0, 2.0, 3.0)
    started = accel_brake_passes(limit, 1.0, 2.0, 3.0, start=(100, 15.0))
    assert periodic[100] < 9.0  # 5 m/s plus 5 m of 2 m/s^2 from the bend behind
    assert started[100] == 15.0  # the car's own speed
    assert started[101] == pytest.approx(math.sqrt(15.0**2 + 4.0))  # accelerating from it
    # braking for the bend ahead of the car stays: the backward pass is periodic
    assert started[94] == pytest.approx(min(periodic[94], math.sqrt(5.0**2 + 6.0)))
    assert np.all(started <= limit) and np.all(np.diff(started[100:120]) >= 0)


def test_the_rejoin_path_starts_at_the_cars_speed(far_line_track):
    """A car let go beside the racing line at speed rejoins it on a path whose profile at the
    car is its speed when the path ahead allows it, not what the lead-in's step back to the line
    just behind the car allows (a car released at 15.7 m/s found 11.4 there, braked in the bend
    and spun)."""
    core, ref = _ref(far_line_track)
    tk, rl = core.track, core.raceline
    s0 = 40.0
    e_line = float(rl.offset_at(s0))
    yaw = float(tk.heading(s0))  # along the centerline, 1 m off the line
    x, y = (float(v) for v in tk.to_cartesian(s0, e_line + 1.0))
    state = np.array([x, y, yaw, 15.0, 0.0, 0.0])  # the line is driven at 18.5 m/s here
    one = (1.0,)  # the shortest blend only: the same path both ways
    fast = GridMerge(GridMergeConfig(rejoin_length_factors=one)).rejoin(ref, core.car, state)
    old = GridMerge(GridMergeConfig(rejoin_from_speed=False, rejoin_length_factors=one)).rejoin(
        ReferencePath(tk, core.car, rl), core.car, state)  # a fresh projection hint
    assert fast is not None and old is not None
    s_car, _ = ref.project_center(state[:2], yaw)
    assert fast.speed_ahead(float(s_car), 0.0, 1) == pytest.approx(15.0, abs=0.3)
    assert old.speed_ahead(float(s_car), 0.0, 1) < 11.0  # 10.3: the lead-in's bend behind the car
    # the geometry is the same path
    np.testing.assert_array_equal(fast.e, old.e)


def test_the_rejoin_blends_over_the_length_with_the_fastest_profile(far_line_track):
    """A car let go along the centerline where the racing line crosses the track at an angle
    rejoins it over a longer blend when the shortest one bends tighter than the car's speed
    allows (the shortest asked 12.9 m/s of a car at 15.9 and it spun)."""
    core, ref = _ref(far_line_track)
    tk, rl = core.track, core.raceline
    s = tk.sample(1.0)
    slope = np.gradient(np.asarray(rl.offset_at(s), dtype=float), 1.0)
    s0 = float(s[int(np.argmax(np.abs(slope)))])  # where the line crosses the track steepest
    e_line = float(rl.offset_at(s0))
    yaw = float(tk.heading(s0))
    x, y = (float(v) for v in tk.to_cartesian(s0, e_line - 0.8 * np.sign(slope[int(np.argmax(np.abs(slope)))])))
    state = np.array([x, y, yaw, 16.0, 0.0, 0.0])
    cfg = GridMergeConfig()
    chosen = GridMerge(cfg)
    path = chosen.rejoin(ref, core.car, state)
    shortest = GridMerge(GridMergeConfig(rejoin_length_factors=(1.0,))).rejoin(
        ReferencePath(tk, core.car, rl), core.car, state)
    assert path is not None and shortest is not None
    s_car, _ = ref.project_center(state[:2], yaw)
    # slowest speed over 120 m (5 x the shortest blend of 15.7 m is inside it)
    slowest = [p.speed_ahead(float(s_car), 120.0, 400) for p in (path, shortest)]
    assert (chosen._end - float(s_car)) % tk.length > 20.0  # a longer blend than the shortest
    assert slowest[0] > slowest[1] + 2.0  # 14.3 against 11.2 m/s
    with pytest.raises(ConfigError):
        GridMergeConfig(rejoin_length_factors=())
    with pytest.raises(ConfigError):
        GridMergeConfig(rejoin_length_factors=(1.0, -2.0))
