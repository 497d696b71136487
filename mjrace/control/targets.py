"""High-level targets: where each car should cross its next checkpoint, and how fast.

A target provider gives every car a target ``(e, v)``: the lateral offset ``e`` (on the
centerline normal, left +) of the lane centre to cross the car's next checkpoint at, and the
target speed there. Three sources (:attr:`TargetConfig.source`):

* ``raceline`` — the racing line's offset and speed at the next checkpoint (no planner);
* ``planner`` — the MCTS high-level planner (:mod:`mjrace.planner`), replanned as checkpoints
  pass (:func:`build_planner` sets one up for a race: its lane grid uses the race's own
  checkpoints, lanes across the usable width, the car's limits);
* ``none`` — zeros (the end-to-end baseline has no high-level target).

Providers read the race's bookkeeping (:class:`~mjrace.sim.race.Race`), the track, the racing
line and the car: no environment. The environments' observation and the hierarchical agent
both get their targets from here.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from mjrace.errors import ConfigError
from mjrace.planner import HighLevelPlanner, PlannerConfig, PlannerLimits
from mjrace.raceline.lanes import LaneGridConfig, make_lane_grid
from mjrace.sim.race import Race, RaceConfig


@dataclass(frozen=True)
class TargetConfig:
    """Where the high-level target (lane, speed) in the observation comes from.

    Attributes:
        source: ``"raceline"`` (the racing line's offset and speed at the next checkpoint),
            ``"planner"`` (the MCTS high-level planner) or ``"none"`` (zeros: end-to-end).
        n_lanes: lanes per checkpoint cross-section for the planner.
        objective: planner objective, ``"raceline"`` (ours) or ``"min_time"`` (Thakkar et al.).
        planner_iterations: MCTS iterations per decision (deterministic budget).
        planner_cars: ``"ego"`` (plan for car 0, the learner; the others follow the racing line's
            targets) or ``"all"``.
        straight_kappa: |curvature| (1/m) below which a place counts as a straight.
        obey_lane_rule: the planner plans in the race's lane-change rule: over a straight with
            the rival near, keeping the lane is its only legal move
            (:attr:`~mjrace.planner.high_level.PlannerConfig.obey_lane_rule`). Off by default
            (the shipped policies were trained without it); the training methods turn it on.
    """

    source: str = "raceline"
    n_lanes: int = 5
    objective: str = "raceline"
    planner_iterations: int = 200
    planner_cars: str = "ego"
    straight_kappa: float = 0.02
    obey_lane_rule: bool = False

    def __post_init__(self) -> None:
        if self.source not in ("raceline", "planner", "none"):
            raise ConfigError(
                f"TargetConfig.source must be 'raceline', 'planner' or 'none', got {self.source!r}"
            )
        if self.planner_cars not in ("ego", "all"):
            raise ConfigError(f"TargetConfig.planner_cars must be 'ego' or 'all', got {self.planner_cars!r}")


def build_planner(
    track, raceline, car, n_checkpoints: int, objective: str = "raceline", n_lanes: int = 5,
    iterations: int = 200, seed: int = 0, config: PlannerConfig | None = None,
    max_lane_change: int = 2, race_config: RaceConfig | None = None,
) -> HighLevelPlanner:
    """A planner on ``n_checkpoints`` equally spaced checkpoints of ``track`` (first at s = 0,
    as the race's), lanes across the width less the car's half width from each wall.

    ``max_lane_change`` lanes may be crossed between two checkpoints (the game's lane-change
    angle limit applies too): the racing line itself crosses up to two of five lanes between
    checkpoints 10 m apart on the small tracks, and a plan that cannot follow it is slow.

    The race's lane-change rule (``race_config``, default :class:`~mjrace.sim.race.RaceConfig`'s):
    its straights (``lane_rule_straight_kappa``) are the grid's, where the objective's
    ``straight_change`` cost applies; with ``PlannerConfig.obey_lane_rule`` a lane change over
    one with the rival within ``lane_rule_range_m`` is not a legal move either
    (``GameConfig.lane_rule_range_m``)."""
    rc = race_config or RaceConfig()
    grid = make_lane_grid(
        track, raceline, n_checkpoints=n_checkpoints, n_lanes=n_lanes, margin=0.5 * float(car.width),
        config=LaneGridConfig(straight_kappa=rc.lane_rule_straight_kappa),
    )
    cfg = config or PlannerConfig()
    cfg = dataclasses.replace(
        cfg,
        game=dataclasses.replace(cfg.game, objective=objective,
                                 lane_rule_range_m=rc.lane_rule_range_m if cfg.obey_lane_rule else None),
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


class NoTargets:
    """Zeros: no high-level target (the end-to-end method)."""

    def __init__(self, race: Race) -> None:
        self.n = race.n_cars

    def reset(self) -> None:
        pass

    def update(self, states: np.ndarray) -> np.ndarray:
        return np.zeros((self.n, 2))


class RacelineTargets:
    """The racing line's offset and speed at each car's next checkpoint."""

    def __init__(self, race: Race, track, raceline) -> None:
        self.race = race
        cs = race.checkpoint_s
        self.offsets = np.asarray([raceline.offset_at(s) for s in cs], dtype=float).reshape(-1)
        xy = track.to_cartesian(cs, self.offsets)
        s_rl, _ = raceline.path.to_frenet(xy, yaw=track.heading(cs))
        self.speeds = np.asarray(raceline.speed(s_rl), dtype=float).reshape(-1)
        self._table = np.stack([self.offsets, self.speeds], axis=1)

    def reset(self) -> None:
        pass

    def update(self, states: np.ndarray) -> np.ndarray:
        race = self.race
        n = race.n_checkpoints
        return self._table[[(r.checkpoints_passed + 1) % n for r in race.records]]


class PlannerTargets:
    """Targets from the MCTS planner (``TargetConfig.source = "planner"``).

    Car 0 is planned for (``planner_cars = "ego"``) or every car (``"all"``); the others get the
    racing line's offset and speed at their next checkpoint.
    """

    def __init__(self, race: Race, track, raceline, car, config: TargetConfig) -> None:
        self.race = race
        self.config = config
        self.fallback = RacelineTargets(race, track, raceline)
        cars = range(race.n_cars) if config.planner_cars == "all" else [0]
        self.planners = {
            i: build_planner(
                track, raceline, car, race.n_checkpoints, config.objective,
                config.n_lanes, config.planner_iterations, seed=i, race_config=race.config,
                config=PlannerConfig(obey_lane_rule=config.obey_lane_rule),
            )
            for i in cars
        }

    def reset(self) -> None:
        for p in self.planners.values():
            p.reset()

    def update(self, states: np.ndarray) -> np.ndarray:
        out = self.fallback.update(states)
        recs = self.race.records
        progress = [r.progress for r in recs]
        e = [r.e for r in recs]
        for i, planner in self.planners.items():
            if not recs[i].done:
                out[i] = planner_target(planner, i, states, progress, e, self.race.time)
        return out

    @property
    def illegal_lane_changes(self) -> dict[int, int]:
        return {i: p.illegal_lane_changes for i, p in self.planners.items()}


TargetProvider = NoTargets | RacelineTargets | PlannerTargets


def make_target_provider(config: TargetConfig, race: Race, track, raceline, car) -> TargetProvider:
    """The provider for ``config.source`` on ``race`` (a racing line is needed unless ``none``)."""
    if config.source == "none":
        return NoTargets(race)
    if config.source == "raceline":
        return RacelineTargets(race, track, raceline)
    return PlannerTargets(race, track, raceline, car, config)
