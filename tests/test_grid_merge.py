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
