"""mjrace: head-to-head autonomous racing in MuJoCo.

Importing :mod:`mjrace` registers the Gymnasium environments (``mjrace/HeadToHead-v0``,
``mjrace/TimeTrial-v0``) when that subpackage is present. Heavy pieces are imported lazily.
"""

from __future__ import annotations

from typing import Any

from mjrace.errors import MjraceError

__version__ = "0.1.0"

__all__ = ["MjraceError", "Track", "World", "__version__"]


def __getattr__(name: str) -> Any:
    if name == "Track":
        from mjrace.tracks import Track

        return Track
    if name == "World":
        from mjrace.sim.world import World

        return World
    if name == "suite":
        import importlib

        return importlib.import_module("mjrace.suite")
    raise AttributeError(f"module 'mjrace' has no attribute {name!r}")


def _register_envs() -> None:
    from mjrace.envs import registration

    registration.register_all()


_register_envs()
