"""The guard around MuJoCo's process-global control callback, for every layer that compiles.

``mujoco.set_mjcb_control`` holds one function for the whole process, and compiling a model
while a Python callback is set fails in MuJoCo. The tire forces of :mod:`mjrace.vehicle.callback`
install such a callback, so anything that compiles a spec while a world may be alive (the track
MJCF export, a world build, a track check) clears it around the compile with :func:`suspended`
or :func:`compile_spec`. This module sits at the bottom of the layers (beside
:mod:`mjrace.errors`) so that the tracks layer can compile without importing the vehicle layer.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import mujoco


@contextlib.contextmanager
def suspended() -> Iterator[None]:
    """Clear the process-global control callback for the duration (compiles need that)."""
    previous = mujoco.get_mjcb_control()
    mujoco.set_mjcb_control(None)
    try:
        yield
    finally:
        mujoco.set_mjcb_control(previous)


def compile_spec(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """``spec.compile()`` with the control callback cleared around it."""
    with suspended():
        return spec.compile()
