"""Simulation: the MuJoCo :class:`~mjrace.sim.world.World`, lidar, race bookkeeping."""

from __future__ import annotations

from typing import Any

__all__ = ["World", "WorldOptions"]


def __getattr__(name: str) -> Any:
    if name in ("World", "WorldOptions"):
        from mjrace.sim import world  # lazy: start-up time

        return getattr(world, name)
    raise AttributeError(f"module 'mjrace.sim' has no attribute {name!r}")
