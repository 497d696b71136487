"""mjrace: head-to-head autonomous racing in MuJoCo.

Importing :mod:`mjrace` registers the Gymnasium environments (``mjrace/HeadToHead-v0``,
``mjrace/TimeTrial-v0``) when that subpackage is present. Heavy pieces are imported lazily.
"""

from __future__ import annotations

import os
from typing import Any

# Every matrix here is tiny (4x4 LQR, 2-variable QPs, 6-state dynamics): BLAS threads only spin,
# and with many environment processes on few cores they cost more than the work itself (a
# 0.1 s race measured 2 s of CPU with OpenBLAS threads, 0.12 s without). Set before numpy
# loads; an explicit setting of the user wins.
for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

# Offscreen rendering without set-up: MuJoCo picks its OpenGL backend once, when it is first
# imported, from MUJOCO_GL; unset, it takes GLFW, which needs a display. With no display and no
# choice made, take EGL (a GPU's, or Mesa's on the CPU). Must run before mujoco is imported.
if "MUJOCO_GL" not in os.environ and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
    os.environ["MUJOCO_GL"] = "egl"
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from mjrace.errors import MjraceError  # noqa: E402  (after the thread settings above)

__version__ = "0.1.0"

__all__ = ["MjraceError", "Track", "World", "__version__"]


def __getattr__(name: str) -> Any:
    if name == "Track":
        from mjrace.tracks import Track  # lazy: start-up time

        return Track
    if name == "World":
        from mjrace.sim.world import World  # lazy: start-up time

        return World
    if name == "suite":
        import importlib

        return importlib.import_module("mjrace.suite")
    raise AttributeError(f"module 'mjrace' has no attribute {name!r}")


def _register_envs() -> None:
    from mjrace.envs import registration  # lazy: start-up time

    registration.register_all()


_register_envs()
