"""The high-level planner: the paper's discrete two-player racing game and its MCTS.

Modules, bottom to top: :mod:`~mjrace.planner.grid` (lane grids), :mod:`~mjrace.planner.rules`
(car limits, objectives, :class:`GameConfig`), :mod:`~mjrace.planner.state` (a player's state),
:mod:`~mjrace.planner.match` (one planning problem), :mod:`~mjrace.planner.game` (the
precomputed tables that make matches), :mod:`~mjrace.planner.mcts` (the search) and
:mod:`~mjrace.planner.high_level` (:class:`HighLevelPlanner`, what agents and targets use).
The planner sees lane grids and states only: it never imports control, envs or train.
"""

from mjrace.planner.game import Game
from mjrace.planner.grid import ArrayLaneGrid, LaneGridLike, oval_lane_grid
from mjrace.planner.high_level import HighLevelPlanner, PlannerConfig
from mjrace.planner.match import Match
from mjrace.planner.mcts import MCTSConfig, SearchResult, search
from mjrace.planner.rules import (
    OBJECTIVES,
    OPPONENT_MODELS,
    GameConfig,
    ObjectiveWeights,
    PlannerLimits,
)
from mjrace.planner.state import PlayerState

__all__ = [
    "OBJECTIVES", "OPPONENT_MODELS", "ArrayLaneGrid", "Game", "GameConfig", "HighLevelPlanner",
    "LaneGridLike", "MCTSConfig", "Match", "ObjectiveWeights", "PlannerConfig", "PlannerLimits",
    "PlayerState", "SearchResult", "oval_lane_grid", "search",
]
