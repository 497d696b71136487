"""Monte-Carlo tree search over the discrete racing game (:mod:`mjrace.planner.game`).

UCT with per-player values: a node belongs to the player who moves there (the one with the
smaller time), and that player picks its child by its own normalised mean return plus the
exploration bonus ``c * sqrt(ln N / n)``. Returns are normalised by the smallest and largest
return seen so far for that player, so ``c`` does not depend on the cost scale. Nodes where
the mover has one legal move, is stuck, or is a ``greedy`` opponent are skipped (the move is
applied at once), so the tree holds real decisions only.

Anytime: stops at an iteration budget or a wall-clock budget, whichever comes first. With an
iteration budget and a seed the result is bitwise reproducible (every random draw comes from
one generator seeded from ``numpy.random.default_rng(seed)``; nothing depends on dict order or
the clock). The plan returned is, for a single decider (no opponent, or an opponent that
does not decide in the tree) the best full game seen; with an ``optimal`` opponent, the most
visited path (robust child), completed by the deterministic default policy.
"""

from __future__ import annotations

import math
import random as _random
import time as _time
from dataclasses import dataclass, field

import numpy as np

from mjrace.errors import ConfigError
from mjrace.planner.match import Match
from mjrace.planner.rules import OBJECTIVES
from mjrace.planner.state import PlayerState


@dataclass
class MCTSConfig:
    """Search settings."""

    depth: int = 10
    """Horizon: checkpoints the ego plans ahead."""
    iterations: int | None = 200
    """Iteration budget (``None``: only the time budget stops the search)."""
    time_budget_s: float | None = None
    """Wall-clock budget in seconds (``None``: only the iteration budget)."""
    exploration: float = 0.5
    """UCT exploration constant ``c`` (returns are normalised to [0, 1])."""
    rollout_epsilon: float = 0.15
    """Probability that a rollout step takes a random legal move instead of the best-ranked."""
    seed: int = 0
    """Seed of the search's random generator."""
    time_check_every: int = 8
    """Iterations between two reads of the clock under a time budget."""

    def __post_init__(self) -> None:
        if self.iterations is None and self.time_budget_s is None:
            raise ConfigError("MCTSConfig: give an iteration budget, a time budget, or both")
        if self.iterations is not None and self.iterations < 1:
            raise ConfigError(f"MCTSConfig.iterations must be >= 1, got {self.iterations}")
        if self.time_budget_s is not None and self.time_budget_s <= 0:
            raise ConfigError(f"MCTSConfig.time_budget_s must be > 0, got {self.time_budget_s}")
        if self.depth < 1:
            raise ConfigError(f"MCTSConfig.depth must be >= 1, got {self.depth}")
        if not 0.0 <= self.rollout_epsilon <= 1.0:
            raise ConfigError("MCTSConfig.rollout_epsilon must be in [0, 1]")


@dataclass
class SearchResult:
    """What a search returns: both players' planned states and search statistics."""

    ego: list[PlayerState]
    """The ego's states from the root (first) to the horizon."""
    opponent: list[PlayerState]
    """The opponent's predicted states from its root (empty without an opponent)."""
    value: float
    """The ego's return (-cost) of the returned plan."""
    iterations: int
    """Iterations run."""
    elapsed_s: float
    """Wall time of the search."""
    nodes: int
    """Tree nodes built."""
    root_moves: int = 0
    """Decisions open to the first decider at the root."""
    extra: dict = field(default_factory=dict)


class _Node:
    __slots__ = (
        "state",
        "mover",
        "moves",
        "next",
        "children",
        "n",
        "w0",
        "w1",
        "parent",
        "best",
        "best_final",
    )

    def __init__(self, state: tuple, mover: int, moves: list, parent: _Node | None) -> None:
        self.state = state
        self.mover = mover
        self.moves = moves
        self.next = 0
        self.children: list[_Node] = []
        self.n = 0
        self.w0 = 0.0
        self.w1 = 0.0
        self.parent = parent
        self.best = -math.inf
        self.best_final: tuple | None = None


def _settle(match: Match, state: tuple) -> tuple[tuple, int, list]:
    """Apply forced moves (single option, stuck player, greedy opponent) until a decision."""
    while True:
        p = match.mover(state)
        if p < 0:
            return state, -1, []
        moves = match.legal_moves(state, p)
        if not moves:
            state = match.stuck(state, p)
        elif len(moves) == 1 or match.forced(p):
            state = match.apply(state, p, moves[0])
        else:
            return state, p, moves


def _principal_leaf(node: _Node) -> tuple[float, _Node]:
    """(ego value, leaf) of the principal variation below ``node`` (see :func:`search`)."""
    if not node.children:
        return node.best, node
    if node.mover == 0:
        return max((_principal_leaf(ch) for ch in node.children), key=lambda vl: vl[0])
    return _principal_leaf(max(node.children, key=lambda ch: (ch.n, ch.w1 / ch.n)))


def search(match: Match, config: MCTSConfig | None = None) -> SearchResult:
    """Run MCTS on ``match`` and return the plan (see the module docstring)."""
    cfg = config or MCTSConfig()
    t_start = _time.perf_counter()
    seed = int(np.random.default_rng(cfg.seed).integers(0, 2**63 - 1))
    rnd = _random.Random(seed).random
    eps = cfg.rollout_epsilon
    c = cfg.exploration
    state, p, moves = _settle(match, match.root)
    root = _Node(state, p, moves, None)
    n_nodes = 1
    lo = [math.inf, math.inf]
    hi = [-math.inf, -math.inf]
    best_r = -math.inf
    best_final = None
    final: tuple | None
    node: _Node | None
    # Seed the best-seen plan with the deterministic greedy lines of both objectives.
    if root.mover >= 0:
        for order in OBJECTIVES:
            final = match.greedy_rollout(root.state, order)
            r0, r1 = match.returns(final)
            lo = [min(lo[0], r0), min(lo[1], r1)]
            hi = [max(hi[0], r0), max(hi[1], r1)]
            if r0 > best_r:
                best_r, best_final = r0, final
    it = 0
    max_it = cfg.iterations if cfg.iterations is not None else 1 << 62
    deadline = t_start + cfg.time_budget_s if cfg.time_budget_s is not None else None
    check = max(1, cfg.time_check_every)
    log = math.log
    sqrt = math.sqrt
    while it < max_it:
        if deadline is not None and it % check == 0 and it > 0 and _time.perf_counter() >= deadline:
            break
        it += 1
        node = root
        # Selection.
        while node.mover >= 0 and node.next >= len(node.moves):
            pm = node.mover
            l_p, h_p = lo[pm], hi[pm]
            span = h_p - l_p
            inv = 1.0 / span if span > 1e-12 else 0.0
            bonus = c * sqrt(log(node.n))
            best: _Node | None = None
            best_u = -math.inf
            for ch in node.children:
                q = (ch.w0 if pm == 0 else ch.w1) / ch.n
                u = (q - l_p) * inv + bonus / sqrt(ch.n)
                if u > best_u:
                    best_u = u
                    best = ch
            assert best is not None  # a decision node has visited children with finite scores
            node = best
        # Expansion.
        if node.mover >= 0:
            m = node.moves[node.next]
            node.next += 1
            st, pc, mv = _settle(match, match.apply(node.state, node.mover, m))
            child = _Node(st, pc, mv, node)
            node.children.append(child)
            n_nodes += 1
            node = child
        # Simulation.
        final = match.rollout(node.state, rnd, eps) if node.mover >= 0 else node.state
        r0, r1 = match.returns(final)
        if r0 < lo[0]:
            lo[0] = r0
        if r0 > hi[0]:
            hi[0] = r0
        if r1 < lo[1]:
            lo[1] = r1
        if r1 > hi[1]:
            hi[1] = r1
        # Backpropagation.
        while node is not None:
            node.n += 1
            node.w0 += r0
            node.w1 += r1
            if r0 > node.best:
                node.best = r0
                node.best_final = final
            node = node.parent

    # The plan: the principal variation, where the ego takes the child with the best game seen
    # along the opponent's predicted replies (its most visited children), then the best game
    # seen through the leaf reached. A greedy seed line replaces it when better for the ego.
    node = _principal_leaf(root)[1]
    final = node.best_final
    if final is None:
        final = match.rollout(node.state, rnd, 0.0) if node.mover >= 0 else node.state
    if best_final is not None and best_r > match.returns(final)[0]:
        final = best_final
    value = match.returns(final)[0]
    elapsed = _time.perf_counter() - t_start
    return SearchResult(
        ego=match.trajectory(final, 0),
        opponent=match.trajectory(final, 1),
        value=value,
        iterations=it,
        elapsed_s=elapsed,
        nodes=n_nodes,
        root_moves=len(root.moves),
    )
