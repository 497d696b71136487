"""Race bookkeeping on synthetic trajectories (no physics): checkpoints, laps, collisions, ends."""

from __future__ import annotations

import numpy as np
import pytest

from mjrace.errors import ConfigError
from mjrace.sim.race import EndReason, Race, RaceConfig
from mjrace.tracks import Track


@pytest.fixture(scope="module")
def oval() -> Track:
    th = np.linspace(0, 2 * np.pi, 120, endpoint=False)
    return Track(np.c_[40 * np.cos(th), 25 * np.sin(th)], 3.5, 3.5, name="oval")


def _states_at(track: Track, s, e, speed=10.0) -> np.ndarray:
    s = np.atleast_1d(np.asarray(s, float))
    e = np.atleast_1d(np.asarray(e, float))
    xy = track.to_cartesian(s, e)
    yaw = track.heading(s)
    st = np.zeros((len(s), 6))
    st[:, :2] = xy
    st[:, 2] = yaw
    st[:, 3] = speed
    return st


def _drive(race: Race, track: Track, speeds, dt=0.02, steps=100000, e=None):
    """Move every car along the centerline at constant speed until the race ends."""
    n = race.n_cars
    s = np.array([r.s for r in race.records])
    e = np.zeros(n) if e is None else np.asarray(e, float)
    for _ in range(steps):
        s = s + np.asarray(speeds) * dt
        race.update(_states_at(track, s, e), dt, np.zeros(n, bool), np.zeros((n, n), bool))
        if race.finished:
            break
    return race


def test_laps_and_lap_times_match_constant_speed(oval):
    race = Race(oval, 2, RaceConfig(laps=2, random_start_side=False, checkpoint_spacing_m=10.0))
    poses, sides = race.grid_poses()
    assert sides.tolist() == [1.0, -1.0]
    race.reset(_states_at(oval, [0.0, 0.0], [1.5, -1.5]))
    _drive(race, oval, [10.0, 8.0], e=[1.5, -1.5])
    r0, r1 = race.records
    assert r0.laps_completed == 2 and r1.laps_completed == 2
    # Laps are measured on the centerline: L / v (to one control step).
    assert r0.lap_times[0] == pytest.approx(oval.length / 10.0, abs=0.03)
    assert r1.lap_times[1] == pytest.approx(oval.length / 8.0, abs=0.03)
    assert race.finish_order == [0, 1] and race.winner == 0
    assert r0.position == 1 and r1.position == 2
    assert r0.end_reason == EndReason.FINISHED
    assert r0.checkpoints_passed == 2 * race.n_checkpoints


def test_race_ends_with_winner_when_not_finish_all(oval):
    race = Race(oval, 2, RaceConfig(laps=1, finish_all=False, random_start_side=False))
    race.reset(_states_at(oval, [0.0, 0.0], [1.5, -1.5]))
    _drive(race, oval, [10.0, 5.0], e=[1.5, -1.5])
    assert race.finished and race.winner == 0
    assert race.records[1].laps_completed == 0
    order = race.finalize_positions()
    assert order == [0, 1] and race.records[1].position == 2


def test_grid_side_is_random_with_equal_chance(oval):
    race = Race(oval, 2, RaceConfig(random_start_side=True))
    lefts = 0
    for seed in range(400):
        _, sides = race.grid_poses(np.random.default_rng(seed))
        lefts += sides[0] > 0
        assert sides[0] == -sides[1]
    assert 160 < lefts < 240


def test_grid_side_can_be_fixed(oval):
    race = Race(oval, 2, RaceConfig(grid_offset_m=1.5, random_start_side=True))
    for side in (1.0, -1.0):
        for seed in range(20):  # whatever the draw
            poses, sides = race.grid_poses(np.random.default_rng(seed), car0_side=side)
            assert sides.tolist() == [side, -side]
            _, e = oval.to_frenet(poses[:, :2])
            assert e[0] == pytest.approx(1.5 * side, abs=1e-6)
    with pytest.raises(ConfigError, match="car0_side"):
        race.grid_poses(car0_side=0.5)


def test_grid_cars_side_by_side_same_longitudinal_position(oval):
    race = Race(oval, 2, RaceConfig(grid_offset_m=1.5, random_start_side=False))
    poses, _ = race.grid_poses()
    s, e = oval.to_frenet(poses[:, :2])
    assert np.allclose(oval.progress_delta(s[0], s[1]), 0.0, atol=1e-6)
    assert e[0] == pytest.approx(1.5, abs=1e-6) and e[1] == pytest.approx(-1.5, abs=1e-6)


def test_collisions_are_events_not_steps(oval):
    race = Race(oval, 2, RaceConfig(random_start_side=False))
    race.reset(_states_at(oval, [0.0, 0.0], [1.5, -1.5]))
    s = np.array([0.0, 0.0])
    wall = np.array([True, False])
    for k in range(30):
        s = s + 0.2
        touching = wall if 5 <= k < 15 or k >= 20 else np.zeros(2, bool)
        race.update(_states_at(oval, s, [1.5, -1.5]), 0.02, touching, np.zeros((2, 2), bool))
    assert race.records[0].wall_collisions == 2
    assert race.records[1].wall_collisions == 0


@pytest.mark.parametrize("merge_s, expected", [(0.1, 1), (0.0, 2)])
def test_a_bounce_back_within_the_merge_time_is_the_same_collision(oval, merge_s, expected):
    """A graze that touches, clears for one control step and touches again (contacts 40 ms apart)
    is one wall collision and one car collision with ``contact_merge_s`` = 0.1, two without."""
    race = Race(oval, 2, RaceConfig(random_start_side=False, contact_merge_s=merge_s))
    race.reset(_states_at(oval, [0.0, 0.0], [1.5, -1.5]))
    s = np.array([0.0, 0.0])
    wall = np.array([True, False])
    cars = np.array([[False, True], [True, False]])
    for k in range(12):
        s = s + 0.2
        on = k in (3, 5)
        race.update(_states_at(oval, s, [1.5, -1.5]), 0.02, wall & on, cars & on)
    assert race.records[0].wall_collisions == expected and race.records[1].wall_collisions == 0
    assert race.records[0].opponent_collisions == expected == race.records[1].opponent_collisions
    with pytest.raises(ConfigError, match="contact_merge_s"):
        RaceConfig(contact_merge_s=-1.0)


def test_rear_end_attribution(oval):
    race = Race(oval, 2, RaceConfig(random_start_side=False))
    # car 1 directly behind car 0 in the same lane, then they touch
    race.reset(_states_at(oval, [5.0, 4.0], [0.0, 0.0]))
    contact = np.array([[False, True], [True, False]])
    race.update(_states_at(oval, [5.1, 4.6], [0.0, 0.0]), 0.02, np.zeros(2, bool), contact)
    assert race.records[1].opponent_collisions_from_behind == 1
    assert race.records[0].opponent_collisions_from_behind == 0
    assert race.records[0].times_hit_from_behind == 1
    assert race.records[0].opponent_collisions == 1 == race.records[1].opponent_collisions


def test_side_by_side_contact_is_not_from_behind(oval):
    race = Race(oval, 2, RaceConfig(random_start_side=False))
    race.reset(_states_at(oval, [5.0, 5.0], [0.4, -0.4]))
    contact = np.array([[False, True], [True, False]])
    race.update(_states_at(oval, [5.2, 5.2], [0.4, -0.4]), 0.02, np.zeros(2, bool), contact)
    assert race.records[0].opponent_collisions == 1
    assert race.records[0].opponent_collisions_from_behind == 0
    assert race.records[1].opponent_collisions_from_behind == 0


def test_stuck_wrong_way_off_track(oval):
    cfg = RaceConfig(stuck_time_s=1.0, stuck_grace_s=0.0, wrong_way_distance_m=5.0,
                     random_start_side=False)
    race = Race(oval, 3, cfg)
    race.reset(_states_at(oval, [10.0, 10.0, 10.0], [0.0, 0.0, 0.0]))
    s = np.array([10.0, 10.0, 10.0])
    e = np.zeros(3)
    for _ in range(100):
        s = s + np.array([0.0, -0.2, 0.2])
        e[2] += 0.1
        st = _states_at(oval, s, e, speed=10.0)
        st[0, 3] = 0.0  # car 0 stands still
        race.update(st, 0.02, np.zeros(3, bool), np.zeros((3, 3), bool))
    reasons = [r.end_reason for r in race.records]
    assert reasons == [EndReason.STUCK, EndReason.WRONG_WAY, EndReason.OFF_TRACK]


def test_stall_ends_a_creeping_car_but_not_a_moving_one(oval):
    """A car that dithers (moving, never still, no net progress) is stuck once it has made less
    than stall_progress_m of new progress in stall_time_s; a slow but steady car is not."""
    cfg = RaceConfig(stall_time_s=2.0, stall_progress_m=2.0, stuck_grace_s=0.5, max_time_s=10.0,
                     random_start_side=False)
    race = Race(oval, 2, cfg)
    race.reset(_states_at(oval, [5.0, 5.0], [0.0, 0.0]))
    dt, t, t_end = 0.02, 0.0, None
    while not race.finished:
        t += dt
        # car 0 oscillates +-0.5 m at 5 m/s (never still); car 1 crawls at 1.5 m/s
        s = np.array([5.0 + 0.5 * np.sin(10.0 * t), 5.0 + 1.5 * t])
        race.update(_states_at(oval, s, [0.0, 0.0], speed=5.0), dt, np.zeros(2, bool), np.zeros((2, 2), bool))
        if race.records[0].done and t_end is None:
            t_end = t
    r0, r1 = race.records
    assert r0.end_reason == EndReason.STUCK
    assert t_end == pytest.approx(2.0, abs=0.05)  # its best progress never grew by 2 m
    assert r1.end_reason == EndReason.TIME_LIMIT
    # Without the rule the dithering car races on to the time limit.
    race = Race(oval, 1, RaceConfig(max_time_s=3.0, random_start_side=False))
    race.reset(_states_at(oval, [5.0], [0.0]))
    t = 0.0
    while not race.finished:
        t += dt
        race.update(_states_at(oval, [5.0 + 0.5 * np.sin(10.0 * t)], [0.0], speed=5.0), dt,
                    np.zeros(1, bool), np.zeros((1, 1), bool))
    assert race.records[0].end_reason == EndReason.TIME_LIMIT


def test_time_limit_truncates(oval):
    race = Race(oval, 1, RaceConfig(max_time_s=1.0))
    race.reset(_states_at(oval, [0.0], [0.0]))
    _drive(race, oval, [5.0])
    assert race.records[0].end_reason == EndReason.TIME_LIMIT
    assert race.time == pytest.approx(1.0, abs=0.021)


@pytest.mark.parametrize(
    "kwargs", [{"laps": 0}, {"checkpoint_spacing_m": 0.0}, {"max_time_s": -1.0},
               {"stall_time_s": -1.0}, {"stall_progress_m": 0.0}]
)
def test_bad_race_config(kwargs):
    with pytest.raises(ConfigError):
        RaceConfig(**kwargs)


def test_a_checkpoint_is_on_a_straight_when_the_segment_just_driven_is():
    """``LaneChangeRule.straight[k]`` judges the change a car makes from checkpoint k - 1 to k
    by that segment's curvature (checked here against the centerline sampled densely)."""
    from mjrace.sim.lane_rule import LaneChangeRule
    from mjrace.tracks.registry import load_track

    track = load_track("oval")
    cps = np.arange(0.0, track.length - 1e-9, 10.0)
    rule = LaneChangeRule(track, cps, 2, n_lanes=5, straight_kappa=0.02, range_m=25.0)
    bounds = np.append(cps, track.length)
    for k in range(len(cps)):
        j = (k - 1) % len(cps)  # the segment from checkpoint k - 1 to k
        s = np.linspace(bounds[j], bounds[j + 1], 200, endpoint=False)
        assert rule.straight[k] == bool(np.max(np.abs(track.curvature(s))) < 0.02), k
    assert rule.straight.any() and not rule.straight.all()


def test_lane_changes_are_illegal_only_on_straights_with_a_rival_near():
    """Thakkar et al.'s rule: a lane change on a straight counts only while another car is near."""
    from mjrace.sim.lane_rule import LaneChangeRule
    from mjrace.tracks.registry import get_track

    track = get_track("test-0")
    cps = np.arange(0.0, track.length, 10.0)
    everywhere_straight = LaneChangeRule(track, cps, 2, n_lanes=5, straight_kappa=10.0, range_m=25.0)
    assert everywhere_straight.straight.all()
    lanes = everywhere_straight
    lanes.update(0, 3, 0.0, rival_near=True)    # lane 2 (centre)
    lanes.update(0, 4, 2.5, rival_near=False)   # to lane 4, alone: legal
    assert lanes.count[0] == 0
    assert lanes.update(0, 5, 0.0, rival_near=True)    # back to the centre with a rival near: illegal
    assert lanes.count[0] == 1
    lanes.update(0, 6, 0.1, rival_near=True)    # same lane: nothing
    assert lanes.count[0] == 1
    nowhere_straight = LaneChangeRule(track, cps, 2, n_lanes=5, straight_kappa=0.0, range_m=25.0)
    assert not nowhere_straight.straight.any()
    nowhere_straight.update(1, 3, 0.0, rival_near=True)
    nowhere_straight.update(1, 4, 2.5, rival_near=True)   # in a corner: legal
    assert nowhere_straight.count[1] == 0


@pytest.mark.parametrize("rival_gap_m, expected", [(5.0, 2), (60.0, 0)])
def test_race_record_counts_illegal_lane_changes(rival_gap_m: float, expected: int):
    """The race itself owns the metric: car 0 weaves between lanes checkpoint after checkpoint on
    a track where every segment counts as straight; with its rival close behind each weave is
    illegal (the first checkpoint only sets the lane), with the rival far behind none is."""
    from mjrace.tracks.registry import get_track

    track = get_track("test-0")
    cfg = RaceConfig(lane_rule_straight_kappa=10.0, lane_rule_range_m=25.0, stuck_grace_s=1e9)
    race = Race(track, 2, cfg)
    s0 = 1.0
    states0 = np.zeros((2, 6))
    for i, s in enumerate((s0, s0 - rival_gap_m)):
        states0[i, :2] = track.to_cartesian(np.array(s % track.length), np.array(0.0))
        states0[i, 2] = float(track.heading(np.array(s % track.length)))
    race.reset(states0)
    wl = float(track.width_left(np.array(0.0)))
    no_contact = np.zeros(2, dtype=bool), np.zeros((2, 2), dtype=bool)
    prev = states0
    for step, e in enumerate((0.0, 0.8 * wl, 0.0)):   # centre, left lane, centre
        s = s0 + 10.0 * (step + 1)
        states = states0.copy()
        for i, si in enumerate((s, s - rival_gap_m)):
            si %= track.length
            states[i, :2] = track.to_cartesian(np.array(si), np.array(e if i == 0 else 0.0))
            states[i, 2] = float(track.heading(np.array(si)))
            states[i, 3] = 10.0
        # two small moves per checkpoint so that the projection follows the car
        mid = 0.5 * (states + prev)
        race.update(mid, 0.5, *no_contact)
        race.update(states, 0.5, *no_contact)
        prev = states
    rec = race.records[0]
    assert rec.checkpoints_passed == 3
    assert rec.illegal_lane_changes == expected
    assert race.summary()[0]["illegal_lane_changes"] == expected


def test_collisions_after_a_cars_race_is_over_do_not_count():
    """A finished car is out of the race: contacts it has afterwards are not its collisions."""
    track = Track(np.array([[0, 0], [100, 0], [100, 50], [0, 50]], dtype=float) * 1.0, 6.0, 6.0)
    race = Race(track, 2, RaceConfig())
    race.reset()
    race.records[0].done = True  # car 0's race is over
    states = np.zeros((2, 6))
    states[1, 0] = 1.0
    race.update(states, 0.02, np.array([True, True]), np.array([[False, True], [True, False]]))
    assert race.records[0].wall_collisions == 0 and race.records[0].opponent_collisions == 0
    assert race.records[1].wall_collisions == 1 and race.records[1].opponent_collisions == 1
