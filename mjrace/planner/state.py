"""A player's discrete state, and the plain-tuple layout a match uses for it (fast to build).
"""

from __future__ import annotations

from dataclasses import dataclass

# --------------------------------------------------------------------------------------------
# States


@dataclass(frozen=True)
class PlayerState:
    """One player's discrete state (the input of :meth:`Game.match`, the output of a plan)."""

    k: int
    """Checkpoint index, unwrapped (lap * K + index)."""
    lane: int
    """Lane index (0 = rightmost)."""
    speed_bin: int
    """Speed bin index."""
    time: float
    """Race time at the checkpoint (s)."""
    wear: float = 0.0
    """Tire wear (wear units; see GameConfig.wear_rate)."""


# A player inside a match is a plain tuple (fast to build); field positions:
_K, _LANE, _B, _T, _WEAR, _LCOST, _NSTR, _HIST, _K0, _DONE, _STUCK = range(11)
# hist: tuple of (lane, time, speed_bin, wear), entry i at checkpoint k0 + i.

