"""Leaving room for a rival alongside (mjrace.control.side_by_side): when the guard holds, what
lane and speed it asks for, the held lane's motion and hand-back, and the start from a
side-by-side grid that it fixes (the LQR trackers of ``lqr`` and ``mcts-lqr``)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mjrace.agents.registry import make_agent
from mjrace.control.lqr import LQRAgent, LQRConfig
from mjrace.control.side_by_side import SideBySide, SideBySideConfig
from mjrace.errors import ConfigError
from mjrace.eval.race_runner import RaceSetup, agent_actions, prepare_race
from mjrace.tracks.sets import track_set


@pytest.fixture(scope="module")
def first_corner_track(tmp_path_factory):
    """A generated track whose racing line crosses from the grid's right slot to the apex of a
    left-hander right after the start, through the left slot's lane: from the side-by-side
    grid the two trackers met there (7 contacts, all in the first 1.5 s)."""
    return track_set("generated:1:seed=2005")[0].race_arg(tmp_path_factory.mktemp("tracks"))


@pytest.fixture(scope="module")
def core(first_corner_track):
    core, _ = prepare_race(RaceSetup(track=first_corner_track, car="h2h", agents=("lqr", "lqr"), laps=1,
                                     seed=0, start_side="left"))
    return core


S0 = 60.0  # where the synthetic states are placed on the track


def _states(core, ego, rival):
    """Every car's ``x, y, yaw, vx, vy, omega`` from ``(s, e, v)`` per car, heading along the
    centerline."""
    rows = []
    for s, e, v in (ego, rival):
        x, y = core.track.to_cartesian(s, e)
        rows.append([float(x), float(y), float(core.track.heading(s)), v, 0.0, 0.0])
    return np.array(rows)


def _lane(value):
    return lambda s: np.full(np.shape(s), value)


def test_a_reference_into_a_rival_alongside_holds_a_lane_beside_it(core):
    car = core.car
    guard = SideBySide(car, SideBySideConfig(), core.dt)
    states = _states(core, (S0, 0.0, 10.0), (S0 + 0.3, 1.0, 10.0))
    hold = guard.check(core.track, states, 0, S0, 0.0, _lane(1.0))
    gap = 2.0 * float(car.width)  # the default clearance: one car width between the sides
    assert hold is not None and hold.rival == 1 and hold.side == 1.0
    assert hold.lane == pytest.approx(1.0 - gap, abs=1e-3)
    assert hold.v_cap == pytest.approx(0.9 * 10.0)  # the rival is ahead: fall in behind it
    # a reference that keeps its distance, or opens it, is left alone
    assert guard.check(core.track, states, 0, S0, 0.0, _lane(0.0)) is None
    assert guard.check(core.track, states, 0, S0, 0.0, _lane(-1.0)) is None
    # the same reference with the rival 5 m ahead: not alongside (CarFollowing's case)
    far = _states(core, (S0, 0.0, 10.0), (S0 + 5.0, 1.0, 10.0))
    assert SideBySide(car, SideBySideConfig(), core.dt).check(core.track, far, 0, S0, 0.0, _lane(1.0)) is None
    # passing (faster by more than pass_margin_mps) or ahead: hold the lane, keep the speed
    passing = _states(core, (S0, 0.0, 12.0), (S0 + 0.3, 1.0, 10.0))
    assert SideBySide(car, SideBySideConfig(), core.dt).check(
        core.track, passing, 0, S0, 0.0, _lane(1.0)).v_cap == math.inf
    ahead = _states(core, (S0, 0.0, 10.0), (S0 - 0.3, 1.0, 10.0))
    assert SideBySide(car, SideBySideConfig(), core.dt).check(
        core.track, ahead, 0, S0, 0.0, _lane(1.0)).v_cap == math.inf
    # off, it never holds
    off = SideBySide(car, SideBySideConfig(enabled=False), core.dt)
    assert off.check(core.track, states, 0, S0, 0.0, _lane(1.0)) is None


def test_a_hold_lasts_until_the_rival_is_release_lengths_away(core):
    car = core.car
    cfg = SideBySideConfig()
    between = 0.5 * (cfg.alongside_lengths + cfg.release_lengths) * float(car.length)
    states = _states(core, (S0, 0.0, 10.0), (S0 + between, 1.0, 10.0))
    fresh = SideBySide(car, cfg, core.dt)
    assert fresh.check(core.track, states, 0, S0, 0.0, _lane(1.0)) is None
    held = SideBySide(car, cfg, core.dt)
    held.step(core.track, _states(core, (S0, 0.0, 10.0), (S0 + 0.3, 1.0, 10.0)), 0, 0.0, S0, 0.0, 0.0,
              _lane(1.0))
    assert held.hold is not None
    assert held.check(core.track, states, 0, S0, 0.0, _lane(1.0)) is not None


def test_the_held_lane_keeps_the_gap_and_hands_back_on_the_reference(core):
    """Perfect tracking of the guard's lane: it never crosses the held line, and once the rival
    has gone ahead it returns to the reference and hands the car back, on it and moving with
    it."""
    car, dt = core.car, core.dt
    guard = SideBySide(car, SideBySideConfig(), dt)
    reference = _lane(1.0)
    gap = 2.0 * float(car.width)
    s, e, rate, t = S0, 0.0, 0.0, 0.0
    rival_s = S0 + 0.3
    lanes, handed_back = [], None
    for k in range(400):
        v_rival = 10.0 if k < 50 else 14.0  # alongside for 1 s, then it pulls away
        request = guard.step(core.track, _states(core, (s, e, 10.0), (rival_s, 1.0, v_rival)), 0, t, s, e,
                             rate, reference)
        if request is None:
            if k > 0:
                handed_back = k
                break
        else:
            e, rate = request.lane, request.rate
            lanes.append((e, request.hold is not None))
        s += 10.0 * dt
        rival_s += v_rival * dt
        t += dt
    assert handed_back is not None, "the guard never handed the car back"
    held = [lane for lane, holding in lanes if holding]
    assert held and max(held) <= 1.0 - gap + 1e-6  # never past the held line
    assert abs(e - 1.0) < SideBySideConfig().handover_m + 1e-6  # handed back on the reference
    assert abs(rate) < SideBySideConfig().handover_rate_mps + 1e-6
    # the lane moved smoothly: sideways speed within the bound at every step
    de = np.diff([lane for lane, _ in lanes]) / dt
    assert np.max(np.abs(de)) <= SideBySideConfig().lane_rate_mps + 1e-6


def test_the_returning_lane_keeps_up_with_a_fast_reference(core):
    """On the way back the lane moves with the reference and closes on it at a bounded speed:
    a reference crossing the track at 4.5 m/s (faster than ``lane_rate_mps``) stays within reach,
    where a lane bounded absolutely fell 1.4 m behind it and was let go there (a spin)."""
    car, dt, cfg = core.car, core.dt, SideBySideConfig()
    guard = SideBySide(car, cfg, dt)
    ramp: dict[str, float] = {}
    slope = 4.5 / 10.0  # m per m at 10 m/s: 4.5 m/s sideways

    def reference(pts):
        pts = np.asarray(pts, dtype=float)
        if "s" not in ramp:
            return np.full(np.shape(pts), 1.0)
        return np.clip(1.0 - slope * (pts - ramp["s"]), -2.5, 1.0)

    s, e, rate, t = S0, 0.0, 0.0, 0.0
    rival_s = S0 + 0.3
    gaps = []
    for k in range(300):
        v_rival = 10.0 if k < 50 else 14.0
        request = guard.step(core.track, _states(core, (s, e, 10.0), (rival_s, 1.0, v_rival)), 0, t, s, e,
                             rate, reference)
        if request is None:
            if k > 0:
                break
        else:
            if request.hold is None and "s" not in ramp:
                ramp["s"] = s  # the return begins: the reference starts across the track
            e, rate = request.lane, request.rate
            ref_here, ref_ahead = (float(v) for v in reference(np.array([s, s + 10.0 * cfg.lane_time_constant_s])))
            if "s" in ramp and s - ramp["s"] > 4.0 and ref_ahead > -2.5:  # 0.4 s into the return, on the ramp
                gaps.append(abs(e - ref_here))
        s += 10.0 * dt
        rival_s += v_rival * dt
        t += dt
    assert "s" in ramp and gaps, "the guard never held and returned"
    assert max(gaps) < 0.2  # bounded absolutely (3 m/s), the lane fell 0.27 m behind here, and further
    assert request is None and abs(e - float(reference(np.array([s]))[0])) < 0.4  # handed back near it


def _contacts_in_first_lap(track_arg, guard_on: bool) -> tuple[int, int, int]:
    """``mcts-lqr`` (left slot) against ``lqr`` for one lap: opponent contacts and each car's
    wall contacts."""
    off = SideBySideConfig(enabled=guard_on)
    lqr = LQRAgent(LQRConfig(side_by_side=off))
    mcts = make_agent("mcts-lqr")
    mcts.tracker.config = dataclasses.replace(mcts.tracker.config, side_by_side=off)
    core, agents = prepare_race(RaceSetup(track=track_arg, car="h2h", agents=("mcts-lqr", "lqr"), laps=1,
                                          seed=0, start_side="left"), agents=[mcts, lqr])
    actions = np.zeros((2, 2))
    while not core.race.finished:
        agent_actions(core, agents, actions)
        core.step(actions)
    recs = core.race.records
    assert all(r.laps_completed == 1 for r in recs), [r.end_reason for r in recs]
    return recs[0].opponent_collisions, recs[0].wall_collisions, recs[1].wall_collisions


def test_the_side_by_side_start_has_no_contact(first_corner_track):
    contacts, walls0, walls1 = _contacts_in_first_lap(first_corner_track, guard_on=True)
    assert (contacts, walls0, walls1) == (0, 0, 0)
    # without the guard the two cars meet in the first corner (the test can tell)
    contacts_off, _, _ = _contacts_in_first_lap(first_corner_track, guard_on=False)
    assert contacts_off > 0


def test_bad_side_by_side_settings_are_rejected():
    for bad in ({"alongside_lengths": 0.0}, {"horizon_s": -1.0}, {"clearance_widths": -0.5},
                {"yield_fraction": 1.5}, {"samples": 0}, {"release_lengths": 1.0}, {"lane_rate_mps": 0.0}):
        with pytest.raises(ConfigError):
            SideBySideConfig(**bad)
