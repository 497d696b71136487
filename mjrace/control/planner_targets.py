"""The MCTS planner as the high-level target source of a race (env observation, agents).

:func:`build_planner` makes a :class:`~mjrace.control.planner.HighLevelPlanner` for a race: its
lane grid uses the race's own checkpoints (so a planned checkpoint is a race checkpoint), lanes
across the usable width (the car's half width kept from each wall) and the car's limits.
:class:`PlannerTargets` gives each planned car the planner's target at its next checkpoint; cars
not planned for get the racing line's target.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mjrace.control.game import PlannerLimits
from mjrace.control.planner import HighLevelPlanner, PlannerConfig


def build_planner(
    track, raceline, car, n_checkpoints: int, objective: str = "raceline", n_lanes: int = 5,
    iterations: int = 200, seed: int = 0, config: PlannerConfig | None = None,
    max_lane_change: int = 2,
) -> HighLevelPlanner:
    """A planner on ``n_checkpoints`` equally spaced checkpoints of ``track`` (first at s = 0,
    as the race's), lanes across the width less the car's half width from each wall.

    ``max_lane_change`` lanes may be crossed between two checkpoints (the game's lane-change
    angle limit applies too): the racing line itself crosses up to two of five lanes between
    checkpoints 10 m apart on the small tracks, and a plan that cannot follow it is slow."""
    from mjrace.raceline.lanes import make_lane_grid

    grid = make_lane_grid(
        track, raceline, n_checkpoints=n_checkpoints, n_lanes=n_lanes, margin=0.5 * float(car.width)
    )
    cfg = config or PlannerConfig()
    cfg = dataclasses.replace(
        cfg,
        game=dataclasses.replace(cfg.game, objective=objective),
        mcts=dataclasses.replace(cfg.mcts, iterations=iterations, seed=seed),
    )
    limits = PlannerLimits.from_car(car, max_lane_change=max_lane_change)
    return HighLevelPlanner(grid, limits, cfg)


def nearest_other(states: np.ndarray, i: int) -> int | None:
    """Index of the car nearest to car ``i`` (``None`` when it races alone)."""
    if len(states) < 2:
        return None
    d = (states[:, 0] - states[i, 0]) ** 2 + (states[:, 1] - states[i, 1]) ** 2
    d[i] = np.inf
    return int(np.argmin(d))


def planner_target(
    planner: HighLevelPlanner, i: int, states: np.ndarray, progress, e, time: float
) -> tuple[float, float]:
    """The planner's ``(e, v)`` target for car ``i`` against its nearest rival.

    ``progress`` and ``e`` are every car's unwrapped centerline progress and lateral offset.
    """
    v = float(np.hypot(states[i, 3], states[i, 4]))
    j = nearest_other(states, i)
    if j is None:
        return planner.target(float(progress[i]), float(e[i]), v, time=time)
    vj = float(np.hypot(states[j, 3], states[j, 4]))
    return planner.target(
        float(progress[i]), float(e[i]), v, float(progress[j]), float(e[j]), vj, time=time
    )


class PlannerTargets:
    """Targets from the MCTS planner (``TargetConfig.source = "planner"``).

    Car 0 is planned for (``planner_cars = "ego"``) or every car (``"all"``); the others get the
    racing line's offset and speed at their next checkpoint.
    """

    def __init__(self, core, config) -> None:
        from mjrace.envs.targets import RacelineTargets

        self.core = core
        self.config = config
        self.fallback = RacelineTargets(core)
        cars = range(core.n_cars) if config.planner_cars == "all" else [0]
        self.planners = {
            i: build_planner(
                core.track, core.raceline, core.car, core.race.n_checkpoints, config.objective,
                config.n_lanes, config.planner_iterations, seed=i,
            )
            for i in cars
        }

    def reset(self) -> None:
        for p in self.planners.values():
            p.reset()

    def update(self, states: np.ndarray) -> np.ndarray:
        out = self.fallback.update(states)
        recs = self.core.race.records
        progress = [r.progress for r in recs]
        e = [r.e for r in recs]
        for i, planner in self.planners.items():
            if not recs[i].done:
                out[i] = planner_target(planner, i, states, progress, e, self.core.race.time)
        return out

    @property
    def illegal_lane_changes(self) -> dict[int, int]:
        return {i: p.illegal_lane_changes for i, p in self.planners.items()}
