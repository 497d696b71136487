"""Minimum-time refinement: trade curvature against path length, keep what is faster.

The minimum-curvature line is not the minimum-time line: it is longer than needed, especially
where the car is limited by its engine rather than by grip. Braghin et al. (2008) blend the
minimum-curvature and shortest-path objectives with a weight. We solve the same iterated QP of
:mod:`mjrace.raceline.mincurv` with the (exactly quadratic) shortest-path term added,
``eps * sum |p_{i+1} - p_i|^2``, for a grid of weights ``eps`` (each solve warm-started from
the previous), rank them by the lap time of their speed profile, refine the best weight by
golden-section search on ``log eps``, and accept the result only if its lap time, evaluated
exactly as the minimum-curvature line's, is lower. The corridor bounds are those of the QP, so
the refined line keeps the same clearance.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mjrace.errors import RacelineError
from mjrace.raceline.config import RacelineConfig
from mjrace.raceline.ggv import GGV
from mjrace.raceline.line import raceline_from_offsets
from mjrace.raceline.mincurv import Corridor, MinCurvatureSolver, SolveResult, discrete_curvature
from mjrace.raceline.speed_profile import lap_time, speed_profile_closed
from mjrace.tracks.track import Track


def quick_lap_time(corr: Corridor, alpha: np.ndarray, ggv: GGV) -> float:
    """Lap time of the polyline ``r + alpha n`` (finite-difference curvature), for ranking."""
    p = corr.points(alpha)
    seg = np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
    length = float(seg.sum())
    v, _ = speed_profile_closed(s, discrete_curvature(p), ggv, length)
    return lap_time(s, np.maximum(v, 1e-3), length)


def refine_min_time(
    track: Track,
    corr: Corridor,
    solver: MinCurvatureSolver,
    base: SolveResult,
    line: Any,
    ggv: GGV,
    out_step: float,
    cfg: RacelineConfig,
) -> tuple[Any, dict[str, Any]]:
    """Search the length weight; return the faster of ``line`` and the best refined line."""
    t_base = quick_lap_time(corr, base.alpha, ggv)
    tried: dict[float, tuple[float, np.ndarray]] = {0.0: (t_base, base.alpha)}
    alpha = base.alpha
    best_w, best_t = 0.0, t_base
    worse_in_row = 0
    for w in sorted(cfg.min_time_weights):
        try:
            res = solver.solve(w, alpha)
        except RacelineError:
            break
        alpha = res.alpha
        t = quick_lap_time(corr, alpha, ggv)
        tried[w] = (t, alpha)
        if t < best_t:
            best_w, best_t, worse_in_row = w, t, 0
        else:
            worse_in_row += 1
            if worse_in_row >= 2:
                break
    weights = sorted(tried)
    if best_w > 0 and cfg.min_time_refine_steps > 0:
        i = weights.index(best_w)
        lo = weights[i - 1] if i > 0 and weights[i - 1] > 0 else best_w / 3.0
        hi = weights[i + 1] if i + 1 < len(weights) else best_w * 3.0
        a, b = math.log(lo), math.log(hi)
        golden = (math.sqrt(5.0) - 1.0) / 2.0
        for _ in range(cfg.min_time_refine_steps):
            # Probe the larger of the two sub-intervals around the incumbent.
            c = math.log(best_w)
            x = c - (1 - golden) * (c - a) if (c - a) > (b - c) else c + (1 - golden) * (b - c)
            w = math.exp(x)
            try:
                res = solver.solve(w, tried[best_w][1])
            except RacelineError:
                break
            t = quick_lap_time(corr, res.alpha, ggv)
            tried[w] = (t, res.alpha)
            if t < best_t:
                if x < c:
                    b = c
                else:
                    a = c
                best_w, best_t = w, t
            elif x < c:
                a = x
            else:
                b = x
    info: dict[str, Any] = {
        "weights_tried": len(tried) - 1,
        "best_weight": best_w,
        "lap_time_min_curvature_s": round(float(line.lap_time), 4),
        "accepted": False,
    }
    if best_w > 0:
        cand = raceline_from_offsets(
            track, corr.s, tried[best_w][1], ggv, out_step, corr.width, cfg.v_min_mps
        )
        if cand.lap_time < line.lap_time:
            info["accepted"] = True
            info["lap_time_gain_s"] = round(float(line.lap_time - cand.lap_time), 4)
            return cand, info
    return line, info
