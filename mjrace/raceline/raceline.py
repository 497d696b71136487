"""The one entry point, :func:`compute_raceline`: the minimum-curvature line, then (optionally) a
minimum-time refinement. The result type is :class:`~mjrace.raceline.line.Raceline`.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from mjrace.errors import RacelineError
from mjrace.raceline.clearance import keep_clear
from mjrace.raceline.config import RacelineConfig
from mjrace.raceline.ggv import GGV
from mjrace.raceline.line import LineEvaluation, Raceline, evaluate_line, raceline_from_offsets
from mjrace.raceline.mincurv import MinCurvatureSolver, build_corridor
from mjrace.raceline.mintime import refine_min_time
from mjrace.tracks.track import Track
from mjrace.vehicle.params import load_car

__all__ = ["LineEvaluation", "Raceline", "compute_raceline", "evaluate_line", "resolve_car"]


def resolve_car(car: Any) -> Any:
    """``None`` stays ``None``; a name goes through ``mjrace.vehicle`` ``load_car``."""
    if car is None or not isinstance(car, str | Path):
        return car
    return load_car(car)


def compute_raceline(
    track: Track,
    width: float | None = None,
    car: Any = None,
    ggv: GGV | None = None,
    config: RacelineConfig | None = None,
) -> Raceline:
    """The racing line of ``track``: minimum curvature, then (optionally) a minimum-time refinement.

    Args:
        track: the track (its centerline and widths).
        width: total width the line keeps clear (its centre stays ``width/2`` from each
            boundary); default the car's width plus ``config.width_margin_m`` (at least
            ``config.width_margin_length_frac`` of the car's length).
        car: a ``CarParams`` or a car name; gives the default width and the default g-g-v.
        ggv: the g-g-v of the speed profile; default ``GGV.from_car(car)``.
        config: the settings.

    Raises:
        RacelineError: track narrower than ``width`` somewhere, QP failure or no convergence
            (the message names the place along the track); neither width nor car given.
    """
    cfg = config or RacelineConfig()
    params = resolve_car(car)
    if width is None:
        if params is None:
            raise RacelineError("give the width to keep clear or a car (whose width is used)")
        width = float(params.width) + max(cfg.width_margin_m, cfg.width_margin_length_frac * float(params.length))
    if ggv is None:
        if params is None:
            raise RacelineError("give a g-g-v limit or a car to derive it from")
        ggv = GGV.from_car(params)
    t0 = time.perf_counter()
    corridor = build_corridor(track, float(width), cfg)
    solver = MinCurvatureSolver(corridor, cfg)
    base = solver.solve()
    out_step = cfg.output_step_m or corridor.step

    def build(alpha: np.ndarray) -> Raceline:
        return raceline_from_offsets(
            track, corridor.s, alpha, ggv, out_step, float(width), cfg.v_min_mps
        )

    line = build(base.alpha)
    info: dict[str, Any] = {}
    if cfg.min_time:
        line, info = refine_min_time(track, corridor, solver, base, line, ggv, out_step, cfg)
    # The bounds hold at the QP's samples; keep_clear checks the line between them and solves
    # again on a tightened corridor where it comes closer than width/2 (mjrace.raceline.clearance).
    weight = float(info["best_weight"]) if info.get("accepted") else 0.0
    line, clear = keep_clear(
        track, corridor, lambda a: solver.solve(weight, a).alpha, line, build, cfg
    )
    line.clearance = clear
    line.solve_time_s = time.perf_counter() - t0
    line.iterations = base.iterations
    line.curvature_error = base.curvature_error
    line.min_time = info
    return line
