"""Bench of the MCTS high-level planner: planning time per decision at depth 10.

Decisions are taken at every checkpoint of two laps of the synthetic 200 m oval (40
checkpoints, 5 lanes), with the opponent just ahead, slower, on the racing line; for each
opponent model and objective it reports the median and 90th-percentile wall time per decision at
the default iteration budget, and the plan quality: the ego's return relative to a search with
10x the iterations (``value_gap``, mean of long minus default; 0 is as good). Target: median
<= 20 ms per decision at depth 10.

    python bench/mcts.py [--iterations N] [--quick]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

from mjrace.planner import (
    Game,
    GameConfig,
    MCTSConfig,
    PlannerLimits,
    PlayerState,
    oval_lane_grid,
    search,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=MCTSConfig().iterations)
    ap.add_argument("--depth", type=int, default=10)
    ap.add_argument("--quick", action="store_true", help="one lap, fewer reference searches")
    args = ap.parse_args()
    grid = oval_lane_grid()
    K = len(grid.checkpoint_s)
    ego_lim = PlannerLimits()
    opp_lim = PlannerLimits(a_accel=6.0, v_max=14.0)
    laps = 1 if args.quick else 2
    out: dict = {
        "track": "synthetic oval 200 m, 40 checkpoints, 5 lanes",
        "depth": args.depth,
        "iterations": args.iterations,
        "cases": [],
    }
    t_build = time.perf_counter()
    Game(grid, ego_lim, GameConfig(), opp_lim).tables(0)
    out["table_build_s"] = round(time.perf_counter() - t_build, 4)
    for model in ("none", "greedy", "optimal"):
        for objective in ("raceline", "min_time"):
            game = Game(
                grid, ego_lim, GameConfig(objective=objective, opponent_model=model), opp_lim
            )
            game.tables(0)
            game.tables(1)
            times, gaps, iters = [], [], []
            for lap in range(laps + 1):  # the first lap warms the lazily built move lists
                for k in range(K):
                    kk = lap * K + k
                    ego = PlayerState(kk, int(grid.optimal_lane[k]), 7, 0.0)
                    ko = kk + 1
                    opp = PlayerState(ko, int(grid.optimal_lane[ko % K]), 4, 0.0)
                    cfg = MCTSConfig(iterations=args.iterations, depth=args.depth, seed=kk)
                    res = search(game.match(ego, opp if model != "none" else None, args.depth), cfg)
                    if lap == 0:
                        continue
                    times.append(res.elapsed_s)
                    iters.append(res.iterations)
                    if k % (8 if args.quick else 4) == 0:
                        ref_cfg = MCTSConfig(
                            iterations=10 * args.iterations, depth=args.depth, seed=kk
                        )
                        m = game.match(ego, opp if model != "none" else None, args.depth)
                        ref = search(m, ref_cfg)
                        gaps.append(ref.value - res.value)
            times.sort()
            out["cases"].append(
                {
                    "opponent_model": model,
                    "objective": objective,
                    "decisions": len(times),
                    "median_ms": round(1000 * statistics.median(times), 3),
                    "p90_ms": round(1000 * times[int(0.9 * (len(times) - 1))], 3),
                    "us_per_iteration": round(1e6 * sum(times) / sum(iters), 2),
                    "value_gap_vs_10x": round(statistics.mean(gaps), 4),
                }
            )
    worst = max(c["median_ms"] for c in out["cases"])
    out["worst_median_ms"] = worst
    out["target_median_ms"] = 20.0
    out["meets_target"] = worst <= 20.0
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
