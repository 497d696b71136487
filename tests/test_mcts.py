"""The discrete game and its MCTS: optimal lanes, overtaking, collision rule, feasibility."""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import numpy as np
import pytest

from mjrace.errors import ConfigError, UnknownNameError
from mjrace.planner import (
    ArrayLaneGrid,
    Game,
    GameConfig,
    MCTSConfig,
    PlannerLimits,
    PlayerState,
    oval_lane_grid,
    search,
)

GRID = oval_lane_grid(length=200.0, n_checkpoints=40, n_lanes=5)
K = 40
LIMITS = PlannerLimits(a_accel=8.0, a_brake=12.0, a_lat=15.0, v_max=20.0, max_lane_change=1)
SLOW = PlannerLimits(a_accel=4.0, a_brake=12.0, a_lat=15.0, v_max=9.0, max_lane_change=1)


def opt(k: int) -> int:
    return int(GRID.optimal_lane[k % K])


def independent_violations(game: Game, ego, opp) -> list:
    """The collision rule checked pair by pair, written apart from the game's own checker."""
    w = game.collision_window
    bad = []
    for a in ego[1:]:
        for b in opp[1:]:
            if a.k == b.k and a.lane == b.lane and abs(a.time - b.time) < w:
                bad.append((a, b))
    return bad


def in_lane_swaps(ego, opp) -> list:
    """Overtakes inside one lane: same lane at k and k+1 with the order of times swapped."""
    e = {s.k: s for s in ego}
    o = {s.k: s for s in opp}
    out = []
    for k in e:
        if k + 1 in e and k in o and k + 1 in o:
            if e[k].lane == o[k].lane and e[k + 1].lane == o[k + 1].lane:
                if (e[k].time - o[k].time) * (e[k + 1].time - o[k + 1].time) < 0:
                    out.append(k)
    return out


def check_feasible(game: Game, states, lim: PlannerLimits) -> None:
    """Every step obeys the bins' kinematics, lane reach and the time law (independent check)."""
    w = game.bin_width
    for a, b in zip(states[:-1], states[1:]):
        assert b.k == a.k + 1
        assert abs(b.lane - a.lane) <= lim.max_lane_change
        ka, kb = a.k % K, b.k % K
        d = float(np.linalg.norm(GRID.lane_xy[kb, b.lane] - GRID.lane_xy[ka, a.lane]))
        lo_a, hi_a = a.speed_bin * w, (a.speed_bin + 1) * w
        lo_b, hi_b = b.speed_bin * w, (b.speed_bin + 1) * w
        # All states of bin a can reach bin b: slowest accelerates into it, fastest brakes into it.
        assert math.sqrt(lo_a**2 + 2 * lim.a_accel * d) >= lo_b - 1e-9
        assert math.sqrt(max(hi_a**2 - 2 * lim.a_brake * d, 0.0)) <= hi_b + 1e-9
        mid_b = (b.speed_bin + 0.5) * w
        assert mid_b <= lim.v_max + 1e-9
        v_mean = 0.5 * ((a.speed_bin + 0.5) * w + mid_b)
        assert b.time - a.time == pytest.approx(d / v_mean, rel=1e-9)


def run(game: Game, ego, opp=None, iterations=300, seed=0, depth=10, plan=None):
    return search(game.match(ego, opp, depth, plan), MCTSConfig(iterations=iterations, seed=seed))


@pytest.fixture(scope="module")
def game_none() -> Game:
    return Game(GRID, LIMITS, GameConfig(opponent_model="none"))


@pytest.mark.parametrize("k0", [0, 5, 9, 13, 20, 30, 36])
def test_no_opponent_follows_optimal_lanes(game_none: Game, k0: int) -> None:
    ego = PlayerState(k0, opt(k0), 6, 0.0)
    res = run(game_none, ego)
    assert len(res.ego) == 11
    lanes = [s.lane for s in res.ego[1:]]
    assert lanes == [opt(s.k) for s in res.ego[1:]]
    check_feasible(game_none, res.ego, LIMITS)
    assert res.opponent == []


@pytest.mark.parametrize("where", ["ahead", "behind"])
def test_far_opponent_changes_nothing(where: str) -> None:
    game = Game(GRID, LIMITS, GameConfig(opponent_model="optimal"))
    ego = PlayerState(40, opt(0), 6, 0.0)
    k_opp = 40 + 15 if where == "ahead" else 40 - 12
    res = run(game, ego, PlayerState(k_opp, opt(k_opp), 6, 0.0))
    assert [s.lane for s in res.ego[1:]] == [opt(s.k) for s in res.ego[1:]]
    alone = run(Game(GRID, LIMITS, GameConfig(opponent_model="none")), ego)
    assert res.ego[-1].time == pytest.approx(alone.ego[-1].time, abs=0.05)


@pytest.mark.parametrize("model", ["constant", "greedy", "optimal"])
def test_overtakes_slower_opponent_ahead(model: str) -> None:
    """A slower car just ahead in the optimal lane: pass it in another lane, legally."""
    game = Game(GRID, LIMITS, GameConfig(opponent_model=model), opponent_limits=SLOW)
    k0 = 40  # start of the straight (lap 1), optimal lane is the outer one
    ego = PlayerState(k0, opt(k0), 7, 0.0)
    opp = PlayerState(k0 + 1, opt(k0 + 1), 3, 0.0)  # 5 m ahead at ~7 m/s
    res = run(game, ego, opp, iterations=400)
    assert any(s.lane != opt(s.k) for s in res.ego[1:]), "the plan never leaves the optimal lane"
    # The ego is ahead at the horizon checkpoint.
    o = {s.k: s for s in res.opponent}
    k_h = res.ego[-1].k
    t_opp_h = o[k_h].time if k_h in o else math.inf
    assert res.ego[-1].time < t_opp_h
    assert independent_violations(game, res.ego, res.opponent) == []
    assert in_lane_swaps(res.ego, res.opponent) == []
    assert game.collision_violations(res.ego, res.opponent) == []
    check_feasible(game, res.ego, LIMITS)
    if model != "constant":
        check_feasible(game, res.opponent, SLOW)


def test_in_lane_swap_rule_alone_prevents_driving_through() -> None:
    """With a zero collision window only the in-lane swap rule is left: the ego must still not
    pass the slower car inside its lane."""
    cfg = GameConfig(opponent_model="constant", collision_m=0.0)
    game = Game(GRID, LIMITS, cfg, opponent_limits=SLOW)
    ego = PlayerState(40, opt(40), 7, 0.0)
    opp = PlayerState(41, opt(41), 3, 0.0)
    res = run(game, ego, opp, iterations=400)
    # Without the window, only the in-lane swap rule remains; the plan still must not swap.
    assert in_lane_swaps(res.ego, res.opponent) == []


def test_collision_rule_filters_moves() -> None:
    game = Game(GRID, LIMITS, GameConfig(opponent_model="fixed"))
    ego = PlayerState(40, 0, 5, 0.0)
    free = game.match(ego, None, 5)
    moves = free.legal_moves(free.root, 0)
    lane0 = [m for m in moves if m[0] == 0]
    assert lane0
    # An opponent plan occupying (41, lane 0) right when the ego would arrive there.
    t_arrive = lane0[0][2]
    plan = [
        PlayerState(40, 0, 5, t_arrive - 0.3),
        PlayerState(41, 0, 5, t_arrive),
        PlayerState(42, 0, 5, t_arrive + 0.3),
    ]
    m = game.match(ego, None, 5, opponent_plan=plan)
    legal = m.legal_moves(m.root, 0)
    w = game.collision_window
    for mv in legal:
        if mv[0] == 0:
            assert abs(mv[2] - t_arrive) >= w
    assert len(legal) < len(moves)
    assert any(mv[0] == 1 for mv in legal)


@pytest.mark.parametrize("rule_m", [None, 30.0])
def test_lane_rule_keeps_the_lane_over_straights_with_the_rival_near(rule_m) -> None:
    """``GameConfig.lane_rule_range_m``: over a straight segment, with the other player within
    the range along the track, the only legal moves keep the lane; far away, or off a
    straight, or with the rule off, lane changes stay legal. Searched plans obey it."""
    game = Game(GRID, LIMITS, GameConfig(opponent_model="optimal", lane_rule_range_m=rule_m))
    straight = [k for k in range(K) if GRID.is_straight[k]]
    bend = [k for k in range(K) if not GRID.is_straight[k]]
    assert straight and bend
    k0 = K + straight[len(straight) // 2]
    ego = PlayerState(k0, 2, 5, 0.0)
    near = game.match(ego, PlayerState(k0 - 2, 2, 5, -0.3), 6)  # 10 m behind
    lanes = {m[0] for m in near.legal_moves(near.root, 0)}
    if rule_m is None:
        assert lanes == {1, 2, 3}
    else:
        assert lanes == {2}
        res = search(near, MCTSConfig(iterations=200, seed=0))
        for a, b in zip(res.ego[:-1], res.ego[1:]):  # the plan: no change over a straight ...
            opp = [o for o in res.opponent if o.k <= a.k]
            gap = abs(game.S(a.k) - game.S(opp[-1].k)) if opp else math.inf
            if GRID.is_straight[a.k % K] and gap < rule_m:  # ... while the rival is near
                assert b.lane == a.lane, (a, b)
    far = game.match(ego, PlayerState(k0 - 10, 2, 5, -3.0), 6)  # 50 m behind
    assert {m[0] for m in far.legal_moves(far.root, 0)} == {1, 2, 3}
    kb = K + bend[len(bend) // 2]
    in_bend = game.match(PlayerState(kb, 2, 5, 0.0), PlayerState(kb - 2, 2, 5, -0.3), 6)
    assert len({m[0] for m in in_bend.legal_moves(in_bend.root, 0)}) > 1


def test_game_checker_finds_violations() -> None:
    game = Game(GRID, LIMITS, GameConfig())
    a = [PlayerState(0, 1, 5, 0.0), PlayerState(1, 1, 5, 0.5), PlayerState(2, 1, 5, 1.0)]
    b = [PlayerState(0, 2, 5, 0.0), PlayerState(1, 1, 5, 0.5 + 0.5 * game.collision_window)]
    assert len(game.collision_violations(a, b)) == 1
    # Same lane at 1 and 2, order swapped between them (a passes c2 inside the lane) -> caught.
    c2 = [PlayerState(1, 1, 5, 0.3), PlayerState(2, 1, 5, 1.6)]
    assert game.collision_violations(a, c2, skip_first=False)
    # Passing in the next lane, side by side at the same time: legal.
    c = [PlayerState(0, 1, 5, -0.1), PlayerState(1, 2, 5, 0.5), PlayerState(2, 2, 5, 1.0)]
    assert game.collision_violations(a, c) == []


def test_deterministic_for_a_seed() -> None:
    game = Game(GRID, LIMITS, GameConfig(opponent_model="optimal"), opponent_limits=SLOW)
    ego, opp = PlayerState(44, opt(44), 6, 0.0), PlayerState(45, opt(45), 3, 0.1)
    a = run(game, ego, opp, iterations=250, seed=7)
    b = run(
        Game(GRID, LIMITS, GameConfig(opponent_model="optimal"), opponent_limits=SLOW),
        ego,
        opp,
        iterations=250,
        seed=7,
    )
    assert a.ego == b.ego and a.opponent == b.opponent
    assert a.value == b.value and a.nodes == b.nodes


def test_all_states_transition_rule() -> None:
    """Every feasible bin pair: all speeds of the first bin reach some speed of the second."""
    game = Game(GRID, LIMITS, GameConfig())
    w = game.bin_width
    for k in (0, 12):
        for b in range(game.n_speed_bins):
            for b2 in range(game.n_speed_bins):
                if not game.feasible(0, k, 2, b, 2, b2):
                    continue
                d = float(game.dist[k, 2, 2])
                for v in np.linspace(b * w, (b + 1) * w, 7):
                    top = math.sqrt(v * v + 2 * LIMITS.a_accel * d)
                    bot = math.sqrt(max(v * v - 2 * LIMITS.a_brake * d, 0.0))
                    assert top >= b2 * w - 1e-9 and bot <= (b2 + 1) * w + 1e-9


def test_corner_speed_cap() -> None:
    game = Game(GRID, LIMITS, GameConfig(opponent_model="none"))
    res = run(game, PlayerState(8, opt(8), 9, 0.0))  # full speed into the first half circle
    for s in res.ego[1:]:
        kap = GRID.kappa[s.k % K] / (1 - GRID.kappa[s.k % K] * GRID.lane_offsets[s.k % K, s.lane])
        if kap > 0:
            assert (s.speed_bin + 0.5) * game.bin_width <= math.sqrt(LIMITS.a_lat / kap) + 1e-9


def test_min_time_at_least_as_fast_as_raceline() -> None:
    ego = PlayerState(40, opt(40), 6, 0.0)
    times = {}
    for obj in ("raceline", "min_time"):
        game = Game(GRID, LIMITS, GameConfig(objective=obj, opponent_model="none"))
        res = run(game, ego, iterations=1500, depth=16)
        times[obj] = res.ego[-1].time
        check_feasible(game, res.ego, LIMITS)
    assert times["min_time"] <= times["raceline"] + 1e-9


def test_anytime_time_budget() -> None:
    game = Game(GRID, LIMITS, GameConfig(opponent_model="optimal"))
    m = game.match(PlayerState(40, 0, 6, 0.0), PlayerState(41, 0, 3, 0.0), 10)
    t = time.perf_counter()
    res = search(m, MCTSConfig(iterations=None, time_budget_s=0.02))
    wall = time.perf_counter() - t
    assert res.iterations > 0 and len(res.ego) == 11
    assert wall < 0.02 + 0.1  # stops close to the budget (slack for a loaded machine)


def test_bad_input_is_reported() -> None:
    with pytest.raises(UnknownNameError, match="min_time"):
        GameConfig(objective="fastest")
    with pytest.raises(UnknownNameError, match="greedy"):
        GameConfig(opponent_model="smart")
    with pytest.raises(ConfigError, match="budget"):
        MCTSConfig(iterations=None, time_budget_s=None)
    with pytest.raises(ConfigError, match="a_brake"):
        PlannerLimits(a_brake=-1.0)
    bad = ArrayLaneGrid(**{**GRID.__dict__, "optimal_lane": np.full(K, 7)})
    with pytest.raises(ConfigError, match="optimal_lane"):
        Game(bad)
    bad = ArrayLaneGrid(**{**GRID.__dict__, "lane_xy": GRID.lane_xy[:, :3]})
    with pytest.raises(ConfigError, match="lane_xy"):
        Game(bad)
    game = Game(GRID, LIMITS, GameConfig(opponent_model="fixed"))
    with pytest.raises(ConfigError, match="opponent plan"):
        game.match(PlayerState(0, 0, 3, 0.0), PlayerState(1, 0, 3, 0.0), 5)
    with pytest.raises(ConfigError, match="lane 9"):
        game.match(PlayerState(0, 9, 3, 0.0), None, 5)


def test_limits_from_car() -> None:
    h2h = SimpleNamespace(
        m=1.0, D_f=10.0, D_r=10.0, C_m1=15.0, C_m2=0.25, C_roll=0.0, C_d=0.0, v_max=20.0
    )
    lim = PlannerLimits.from_car(h2h)
    assert lim.v_max == 20.0
    assert lim.a_lat == pytest.approx(20.0)
    # Mean drive force over [0, 20] m/s is 15 - 0.25 * 10 = 12.5 N, capped by D_r / m = 10.
    assert lim.a_accel == pytest.approx(10.0)
    orca = SimpleNamespace(
        m=0.041, D_f=0.192, D_r=0.1737, C_m1=0.287, C_m2=0.0545, C_roll=0.0518, C_d=0.00035
    )
    lo = PlannerLimits.from_car(orca)
    assert 0 < lo.a_accel <= 0.1737 / 0.041 + 1e-9
    # Without v_max: the full-throttle force vanishes at the top speed.
    v = lo.v_max
    assert 0.287 - 0.0545 * v - 0.0518 - 0.00035 * v * v == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(ConfigError, match="mass"):
        PlannerLimits.from_car(SimpleNamespace(D_f=1.0))


def test_tire_wear_grows_and_reduces_grip() -> None:
    cfg = GameConfig(opponent_model="none", wear_rate=0.01)
    game = Game(GRID, LIMITS, cfg)
    res = run(game, PlayerState(8, opt(8), 7, 0.0, wear=0.0))
    wears = [s.wear for s in res.ego]
    assert all(b >= a for a, b in zip(wears, wears[1:])) and wears[-1] > wears[0]
    fresh, worn = game.tables(0, 0), game.tables(0, cfg.n_wear_bins - 1)
    corner = GRID.kappa > 0
    assert np.all(worn.cap[corner] < fresh.cap[corner])
    worn_res = run(game, PlayerState(8, opt(8), 7, 0.0, wear=10.0))
    assert worn_res.ego[-1].time >= res.ego[-1].time - 1e-9
