"""High-level targets for the observation: where to be at the next checkpoint, how fast.

A target provider gives every car a target ``(e, v)``: the lateral offset ``e`` (on the
centerline normal, left +) of the lane centre to cross the car's next checkpoint at, and the
target speed there. Three sources (``TargetConfig.source``):

* ``raceline`` — the racing line's offset and speed at the next checkpoint (no planner);
* ``planner`` — the MCTS high-level planner (:mod:`mjrace.control.planner`), replanned as
  checkpoints pass;
* ``none`` — zeros (the end-to-end baseline has no high-level target).
"""

from __future__ import annotations

import numpy as np

from mjrace.envs.config import TargetConfig


class NoTargets:
    """Zeros: no high-level target (the end-to-end method)."""

    def __init__(self, core) -> None:
        self.n = core.n_cars

    def reset(self) -> None:
        pass

    def update(self, states: np.ndarray) -> np.ndarray:
        return np.zeros((self.n, 2))


class RacelineTargets:
    """The racing line's offset and speed at each car's next checkpoint."""

    def __init__(self, core) -> None:
        self.core = core
        race = core.race
        rl = core.raceline
        cs = race.checkpoint_s
        self.offsets = np.asarray([rl.offset_at(s) for s in cs], dtype=float).reshape(-1)
        xy = core.track.to_cartesian(cs, self.offsets)
        s_rl, _ = rl.path.to_frenet(xy)
        self.speeds = np.asarray(rl.speed(s_rl), dtype=float).reshape(-1)
        self._table = np.stack([self.offsets, self.speeds], axis=1)

    def reset(self) -> None:
        pass

    def update(self, states: np.ndarray) -> np.ndarray:
        race = self.core.race
        n = race.n_checkpoints
        return self._table[[(r.checkpoints_passed + 1) % n for r in race.records]]


def make_target_provider(config: TargetConfig, core):
    """The provider for ``config.source``."""
    if config.source == "none":
        return NoTargets(core)
    if config.source == "raceline":
        return RacelineTargets(core)
    from mjrace.control.planner_targets import PlannerTargets

    return PlannerTargets(core, config)
