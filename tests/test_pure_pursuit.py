"""Pure pursuit: laps in the World on the racing line and on the centerline fallback."""

from __future__ import annotations

import numpy as np
import pytest

from mjrace.agents import agent_names, make_agent
from mjrace.control.agent import AgentContext, AgentObservation
from mjrace.control.pure_pursuit import PurePursuitAgent, PurePursuitConfig
from mjrace.errors import ConfigError


def drive(world, track, agent, context, seconds: float, laps: int = 1):
    walls, chassis = set(world.wall_geom_ids.tolist()), set(world.chassis_geom_ids.tolist())
    agent.reset(context, seed=0)
    p = track.to_cartesian(0.0, 0.0)
    world.reset(poses=[(p[0], p[1], float(track.heading(0.0)), 0.0)])
    s_prev, progress, contacts, lap_times, t0 = 0.0, 0.0, 0, [], 0.0
    dt = world.control_dt
    for k in range(int(seconds / dt)):
        world.step(np.asarray(agent.act(AgentObservation(states=world.car_states())))[None])
        d = world.data
        for c in d.contact[: d.ncon]:
            g1, g2 = int(c.geom[0]), int(c.geom[1])
            contacts += (g1 in walls and g2 in chassis) or (g2 in walls and g1 in chassis)
        s, _ = track.to_frenet(world.car_states()[0][:2], s_hint=s_prev)
        progress += float(track.progress_delta(s, s_prev))
        s_prev = float(s)
        if progress >= track.length * (len(lap_times) + 1):
            lap_times.append((k + 1) * dt - t0)
            t0 = (k + 1) * dt
            if len(lap_times) >= laps:
                break
    return lap_times, contacts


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


def test_registered():
    assert {"pure-pursuit", "lqr"} <= set(agent_names())
    assert isinstance(make_agent("pure-pursuit"), PurePursuitAgent)


def test_pure_pursuit_laps_on_racing_line(setup):
    track, world, raceline = setup
    ctx = AgentContext(track=track, car=world.cars[0], raceline=raceline, n_cars=1)
    laps, contacts = drive(world, track, make_agent("pure-pursuit"), ctx, seconds=30.0)
    assert len(laps) == 1 and contacts == 0
    assert laps[0] < 1.6 * raceline.lap_time


def test_pure_pursuit_centerline_fallback(setup):
    track, world, _ = setup
    ctx = AgentContext(track=track, car=world.cars[0], raceline=None, n_cars=1)
    laps, contacts = drive(world, track, PurePursuitAgent(), ctx, seconds=40.0)
    assert len(laps) == 1 and contacts == 0


def test_bad_pure_pursuit_settings():
    with pytest.raises(ConfigError):
        PurePursuitConfig(lookahead_min=5.0, lookahead_max=2.0)
    with pytest.raises(ConfigError):
        PurePursuitAgent(bogus=1)


def test_pure_pursuit_tracks_a_planners_path_as_the_hierarchical_low_level():
    """``HierarchicalAgent(low_level="pure-pursuit")`` hands it plan paths and NaN lane targets:
    it follows the path (finite commands, a finished lap), not a NaN lane."""
    from mjrace.control.hierarchical import HierarchicalAgent
    from mjrace.eval.race_runner import RaceSetup, agent_actions, prepare_race

    core, agents = prepare_race(RaceSetup(track="test-0", car="h2h", agents=("pp",), laps=1, seed=0),
                                agents=[HierarchicalAgent(low_level="pure-pursuit")])
    acts = np.zeros((1, 2))
    while not core.race.finished:
        agent_actions(core, agents, acts)
        assert np.all(np.isfinite(acts))
        core.step(acts)
    rec = core.race.records[0]
    assert rec.laps_completed == 1 and rec.wall_collisions == 0


def test_rear_slip_guard_caps_the_throttle_when_the_rear_slides(setup):
    track, world, raceline = setup
    agent = PurePursuitAgent()
    agent.reset(AgentContext(track=track, car=world.cars[0], raceline=raceline, n_cars=1), seed=0)
    p = track.to_cartesian(20.0, 0.0)
    yaw = float(track.heading(20.0))
    gripping = np.array([[p[0], p[1], yaw, 6.0, 0.0, 0.0]])
    sliding = np.array([[p[0], p[1], yaw, 6.0, -3.0, 0.0]])  # rear slip atan(3/6): past the peak
    assert agent.act(AgentObservation(states=gripping))[0] > 0.5  # accelerating to the profile
    agent.reset(AgentContext(track=track, car=world.cars[0], raceline=raceline, n_cars=1), seed=0)
    assert agent.act(AgentObservation(states=sliding))[0] <= -0.49  # the guard brakes
    off = PurePursuitAgent(rear_slip_guard=0.0)
    off.reset(AgentContext(track=track, car=world.cars[0], raceline=raceline, n_cars=1), seed=0)
    assert off.act(AgentObservation(states=sliding))[0] > 0.5


def test_the_aim_point_keeps_a_margin_from_the_boundaries(setup):
    track, world, raceline = setup
    agent = PurePursuitAgent()
    agent.reset(AgentContext(track=track, car=world.cars[0], raceline=raceline, n_cars=1), seed=0)
    keep = 0.5 * world.cars[0].width + agent.config.aim_margin_m
    for s in (5.0, 17.0, 33.0):
        wl, wr = track.widths_at(s)
        for e, expected in ((wl - 0.05, wl - keep), (-wr + 0.05, -wr + keep), (0.3, 0.3)):
            p = agent._inside(track.to_cartesian(s, e))
            s1, e1 = track.project_near(float(p[0]), float(p[1]), s)
            assert e1 == pytest.approx(expected, abs=1e-6) and s1 == pytest.approx(s, abs=1e-6)
    with pytest.raises(ConfigError, match="aim_margin_m"):
        PurePursuitConfig(aim_margin_m=-0.1)
