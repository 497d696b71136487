"""HighLevelPlanner: discretisation, caching and replanning, targets, closed-loop overtaking."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from mjrace.errors import ConfigError
from mjrace.planner import (
    GameConfig,
    HighLevelPlanner,
    MCTSConfig,
    PlannerConfig,
    PlannerLimits,
    oval_lane_grid,
)

GRID = oval_lane_grid(length=200.0, n_checkpoints=40, n_lanes=5, width=10.0)
K, L = 40, 5
LIMITS = PlannerLimits(a_accel=8.0, a_brake=12.0, a_lat=15.0, v_max=20.0)


def make(model: str = "optimal", iterations: int = 150, **game) -> HighLevelPlanner:
    cfg = PlannerConfig(
        game=GameConfig(opponent_model=model, **game), mcts=MCTSConfig(iterations=iterations)
    )
    return HighLevelPlanner(GRID, LIMITS, cfg)


def test_discretize() -> None:
    pl = make()
    # 2 laps + 12 m: past checkpoint 2 (at 10 m) of lap 2 -> unwrapped 82; e = 1.2 m -> lane 3
    st = pl.discretize(400.0 + 12.0, 1.2, 13.5, time=30.0)
    assert st.k == 2 * K + 2
    assert st.lane == 3  # edges -5,-3,-1,1,3,5
    assert st.speed_bin == 6  # bins of 2 m/s
    assert st.time == pytest.approx(30.0 - 2.0 / 13.5)
    # Just behind the start line: the last checkpoint of the previous lap.
    st = pl.discretize(-1.0, -9.0, 0.0, time=0.0)
    assert st.k == -1 and st.lane == 0 and st.speed_bin == 0
    with pytest.raises(ConfigError, match="finite"):
        pl.discretize(float("nan"), 0.0, 1.0, 0.0)


def test_target_is_next_checkpoint_of_plan_and_cached_between_checkpoints() -> None:
    pl = make(model="none")
    e, v = pl.target(1.0, -4.0, 12.0, time=0.0)
    plan = pl.plan_cache
    assert plan is not None and plan.root_k == 0 and len(plan.ego) == 11
    nxt = plan.ego[1]
    assert e == pytest.approx(GRID.lane_offsets[1, nxt.lane])
    assert v == pytest.approx((nxt.speed_bin + 0.5) * pl.game.bin_width)
    n = pl.n_replans
    for s in (1.5, 2.5, 4.9):  # still before checkpoint 1 at 5 m
        pl.target(s, -4.0, 12.0, time=s / 12.0)
    assert pl.n_replans == n and pl.plan_cache is plan
    pl.target(5.2, -4.0, 12.0, time=0.45)
    assert pl.n_replans == n + 1 and pl.plan_cache.root_k == 1
    # Padding past the plan's end with the racing line.
    tg = pl.targets_of(pl.plan_cache, 12)
    kk = (pl.plan_cache.root_k + 12) % K
    assert tg[-1] == pytest.approx(
        (GRID.lane_offsets[kk, GRID.optimal_lane[kk]], GRID.raceline_speed[kk])
    )


def test_far_opponent_behind_is_ignored() -> None:
    pl = make()
    plan = pl.plan(100.0, -4.0, 12.0, opp_s=40.0, opp_e=-4.0, opp_v=12.0, time=5.0)
    assert plan.opponent == []
    plan = pl.plan(100.0, -4.0, 12.0, opp_s=95.0, opp_e=-4.0, opp_v=12.0, time=5.0)
    assert plan.opponent and plan.opponent[0].k == pl.checkpoint(95.0)
    with pytest.raises(ConfigError, match="opp_e"):
        pl.plan(100.0, -4.0, 12.0, opp_s=95.0, time=5.0)


def test_illegal_lane_changes_counted_on_straights_only() -> None:
    pl = make(model="none", iterations=20)
    # Straight (checkpoints 0..7): change lane between checkpoints 1 and 2, and 2 and 3.
    for s, e in ((0.5, -4.0), (5.5, -4.0), (10.5, -2.0), (15.5, 0.0), (20.5, 0.0)):
        pl.target(s, e, 10.0, time=s / 10.0)
    assert pl.illegal_lane_changes == 2
    # In the half circle (checkpoints 8..19) lane changes are legal.
    for s, e in ((45.5, 0.0), (50.5, 2.0), (55.5, 4.0)):
        pl.target(s, e, 10.0, time=s / 10.0)
    assert pl.illegal_lane_changes == 2
    assert pl.wear[0] > 0.0
    pl.reset()
    assert pl.illegal_lane_changes == 0 and pl.plan_cache is None


def drive(pl: HighLevelPlanner, t_end: float, v_opp: float, s_ego: float, s_opp: float):
    """A point-mass ego tracking the planner's targets behind a constant-speed opponent.

    The ego's speed moves to the target speed within the car's limits, its lateral offset to
    the target offset at a bounded lateral speed (the lane-change angle). Returns the histories.
    """
    dt = 0.02
    e_ego, v_ego = float(GRID.lane_offsets[0, GRID.optimal_lane[0]]), 10.0
    hist = []
    t = 0.0
    tan_max = math.tan(math.radians(pl.config.game.max_lane_change_angle_deg))
    while t < t_end:
        kk = pl.checkpoint(s_opp) % K
        e_opp = float(GRID.lane_offsets[kk, GRID.optimal_lane[kk]])
        e_t, v_t = pl.target(s_ego, e_ego, v_ego, s_opp, e_opp, v_opp, time=t)
        dv = np.clip(v_t - v_ego, -LIMITS.a_brake * dt, LIMITS.a_accel * dt)
        v_ego = float(v_ego + dv)
        de_max = tan_max * v_ego * dt
        e_ego = float(e_ego + np.clip(e_t - e_ego, -de_max, de_max))
        s_ego += v_ego * dt
        s_opp += v_opp * dt
        t += dt
        hist.append((t, s_ego, e_ego, s_opp, e_opp))
    return np.array(hist)


@pytest.mark.parametrize("model", ["constant", "greedy", "optimal"])
def test_closed_loop_overtake_of_slower_car(model: str) -> None:
    """End to end: the ego starts 8 m behind a car doing 8 m/s on the racing line, follows the
    planner's targets and gets past without the two point masses overlapping.

    The discrete rule holds at checkpoints; between them the ego is still moving across (it
    learns its next lane at the last checkpoint), so the guaranteed clearance when the cars are
    level is part of a lane: here > 0.5 m across within 1 m along (2 m lanes).
    """
    pl = make(model=model, iterations=150)
    h = drive(pl, t_end=6.0, v_opp=8.0, s_ego=0.5, s_opp=8.5)
    t, s_e, e_e, s_o, e_o = h.T
    assert s_e[-1] > s_o[-1] + 10.0, "the ego never got past"
    level = np.abs(s_e - s_o) < 1.0
    assert level.any()
    assert np.min(np.abs(e_e - e_o)[level]) > 0.5
    assert pl.n_replans >= 10


def test_from_car_params() -> None:
    car = SimpleNamespace(
        m=1.0, D_f=10.0, D_r=10.0, C_m1=15.0, C_m2=0.25, C_roll=0.0, C_d=0.0, v_max=20.0
    )
    pl = HighLevelPlanner(GRID, PlannerLimits.from_car(car), PlannerConfig())
    e, v = pl.target(0.5, -4.0, 15.0, time=0.0)
    assert -5.0 <= e <= 5.0 and 0.0 < v <= 20.0


def test_build_planner_takes_the_races_lane_rule() -> None:
    """The grid's straights are the race's (its ``lane_rule_straight_kappa``); the game's hard
    lane rule is on only with ``PlannerConfig.obey_lane_rule``, at the race's range."""
    import dataclasses

    from mjrace.control.targets import build_planner
    from mjrace.sim.race import RaceConfig
    from mjrace.task.assets import raceline, track
    from mjrace.vehicle import load_car

    tk, car = track("oval"), load_car("h2h")
    line = raceline(tk, car)
    loose = build_planner(tk, line, car, 24, race_config=RaceConfig(lane_rule_straight_kappa=10.0))
    strict = build_planner(tk, line, car, 24, race_config=RaceConfig(lane_rule_straight_kappa=1e-9))
    assert loose.game.is_straight.all() and not strict.game.is_straight.any()
    assert loose.game.config.lane_rule_range_m is None
    rc = RaceConfig(lane_rule_range_m=40.0)
    on = build_planner(tk, line, car, 24, race_config=rc,
                       config=dataclasses.replace(PlannerConfig(), obey_lane_rule=True))
    assert on.game.config.lane_rule_range_m == 40.0


@pytest.mark.parametrize("obey", [False, True])
def test_env_targets_plan_in_the_races_lane_rule_when_asked(obey) -> None:
    """``TargetConfig.obey_lane_rule`` (the training methods turn it on) reaches the planner of
    the environment's targets, at the race's own range."""
    import gymnasium as gym

    env = gym.make("mjrace/HeadToHead-v0", track="test-1",
                   target={"source": "planner", "planner_iterations": 5, "obey_lane_rule": obey},
                   race={"lane_rule_range_m": 33.0}).unwrapped  # fmt: skip
    env.reset(seed=0)
    (planner,) = env.core.observer.targets.planners.values()
    assert planner.game.config.lane_rule_range_m == (33.0 if obey else None)
    env.close()
