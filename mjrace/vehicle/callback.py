"""The process-global MuJoCo control callback that applies the tire forces of eq. 2.

``mujoco.set_mjcb_control`` holds one function for the whole process. This module installs one
dispatcher, :func:`_dispatch`, which finds the :class:`TireForces` registered for the ``MjData``
being stepped (the Python bindings hand the callback the very ``MjData`` object that was
stepped, so a dict keyed by its ``id()`` finds it) and does nothing for unregistered data. Worlds
register on build and unregister on ``close()`` or when garbage collected (``weakref.finalize``),
so dropped worlds leave nothing behind and many worlds can share a process.

Compiling a model while a Python callback is set fails in MuJoCo; :func:`mjrace.mjutil.compile_spec`
and :func:`mjrace.mjutil.suspended` clear it around the compile and restore it after.

Speed: the forces are computed in scalar :mod:`math` on Python floats, read from and written
to MjData's memory with precompiled :class:`struct.Struct` (body axes from ``xmat``); the
generalized forces of all cars are written into ``qfrc_applied`` in one ``pack_into``. numpy on these 3-element problems costs several times
more (measured in ``bench/car.py`` and docs/vehicle.md).
"""

from __future__ import annotations

import struct
import weakref
from collections.abc import Sequence

import mujoco

from mjrace.vehicle.dynamics import Coeffs, body_forces

#: Registered force models by ``id()`` of their ``MjData``.
_REGISTRY: dict[int, TireForces] = {}


class TireForces:
    """Tire forces of every car of one ``MjData``: state from qvel/xmat, forces to qfrc_applied.

    ``inputs[i]`` is car ``i``'s ``[d, delta]`` (throttle, steering in rad), set by the World
    before each control step. ``coeffs[i]`` is its :func:`~mjrace.vehicle.dynamics.model_coeffs`
    tuple (swap it to change the tire scale without a recompile).

    The cars' free joints form one contiguous block of dofs and their bodies one contiguous
    block of ``xmat`` rows, so one precompiled :class:`struct.Struct` reads each block and one
    writes every car's generalized force, straight from and into MjData's memory (byte views of
    the arrays). That is about 1.3 us cheaper per call for two cars than ``tolist()`` and a
    numpy slice assignment (bench/car.py).
    """

    __slots__ = ("data", "body_ids", "dof_adr", "coeffs", "inputs", "_lo", "_hi",
                 "_rows", "_dofs", "_read_x", "_buf_v", "_buf_x", "_buf_f", "_off_dof", "_off_x",
                 "__weakref__")  # fmt: skip

    def __init__(
        self,
        data: mujoco.MjData,
        body_ids: Sequence[int],
        dof_adr: Sequence[int],
        coeffs: Sequence[Coeffs],
    ) -> None:
        self.data = data
        self.body_ids = [int(b) for b in body_ids]
        self.dof_adr = [int(a) for a in dof_adr]
        if len(coeffs) != len(self.body_ids) or len(self.dof_adr) != len(self.body_ids):
            raise ValueError("one body id, dof address and coefficient tuple per car")
        self.coeffs = list(coeffs)
        self.inputs = [[0.0, 0.0] for _ in self.body_ids]
        # all cars' dofs form one contiguous block when the cars are the model's free bodies
        self._lo = min(self.dof_adr)
        self._hi = max(self.dof_adr) + 6
        if self._hi - self._lo != 6 * len(self.dof_adr):
            raise ValueError("car dofs must be contiguous free joints")
        first, last = min(self.body_ids), max(self.body_ids)
        # per car: (start of its 9 xmat entries, start of its 6 qvel entries) in the read blocks
        self._rows = [(9 * (b - first), a - self._lo) for b, a in zip(self.body_ids, self.dof_adr)]
        nv = self._hi - self._lo
        item = data.qvel.itemsize
        self._dofs = struct.Struct(f"{nv}d")  # the cars' block of qvel, and of qfrc_applied
        self._read_x = struct.Struct(f"{9 * (last - first + 1)}d")
        self._buf_v = memoryview(data.qvel).cast("B")
        self._buf_x = memoryview(data.xmat).cast("B")
        self._buf_f = memoryview(data.qfrc_applied).cast("B")
        self._off_dof = self._lo * item
        self._off_x = 9 * first * item

    def __call__(self) -> None:
        # Inside mj_step the callback runs after the position and velocity stages, so xmat
        # (body orientation) is that of the current qpos.
        xm = self._read_x.unpack_from(self._buf_x, self._off_x)
        qv = self._dofs.unpack_from(self._buf_v, self._off_dof)
        out: list[float] = []
        for (r, b), c, u in zip(self._rows, self.coeffs, self.inputs):
            # body x and y axes in the world frame: columns 0 and 1 of the row-major xmat
            exx, eyx, _, exy, eyy, _, exz, eyz, _ = xm[r : r + 9]
            v0, v1, v2 = qv[b], qv[b + 1], qv[b + 2]
            vx = exx * v0 + exy * v1 + exz * v2
            vy = eyx * v0 + eyy * v1 + eyz * v2
            fx, fy, mz = body_forces(c, vx, vy, qv[b + 5], u[0], u[1])
            out += (fx * exx + fy * eyx, fx * exy + fy * eyy, fx * exz + fy * eyz, 0.0, 0.0, mz)
        self._dofs.pack_into(self._buf_f, self._off_dof, *out)


def _dispatch(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    forces = _REGISTRY.get(id(data))
    if forces is not None and forces.data is data:
        forces()


def _install() -> None:
    if mujoco.get_mjcb_control() is not _dispatch:
        mujoco.set_mjcb_control(_dispatch)


def register(forces: TireForces) -> int:
    """Dispatch mj_step calls on ``forces.data`` to ``forces``; returns the key for
    :func:`unregister`."""
    # Keyed by the Python object's id: the bindings pass the very MjData object being stepped,
    # and ``forces`` holds it, so the id cannot be reused while registered (cheaper than
    # reading ``_address``).
    key = id(forces.data)
    _REGISTRY[key] = forces
    _install()
    return key


def unregister(key: int, forces: TireForces | None = None) -> None:
    """Stop dispatching ``key`` (only if it still maps to ``forces`` when given)."""
    current = _REGISTRY.get(key)
    if current is not None and (forces is None or current is forces):
        del _REGISTRY[key]
    if not _REGISTRY and mujoco.get_mjcb_control() is _dispatch:
        # No world left: clear the process-global callback so that plain compiles work again.
        mujoco.set_mjcb_control(None)


def finalizer(owner: object, key: int, forces: TireForces) -> weakref.finalize:
    """Unregister ``forces`` when ``owner`` is garbage collected (or the finalizer is called)."""
    ref = weakref.ref(forces)

    def _drop(key: int = key) -> None:
        f = ref()
        unregister(key, f)

    return weakref.finalize(owner, _drop)


def registered_count() -> int:
    """How many MjData have tire forces registered (for leak tests)."""
    return len(_REGISTRY)
