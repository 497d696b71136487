"""The process-global MuJoCo control callback that applies the tire forces of eq. 2.

``mujoco.set_mjcb_control`` holds one function for the whole process. This module installs one
dispatcher, :func:`_dispatch`, which finds the :class:`TireForces` registered for the ``MjData``
being stepped (the Python bindings hand the callback the very ``MjData`` object that was
stepped, so a dict keyed by its ``id()`` finds it) and does nothing for unregistered data. Worlds
register on build and unregister on ``close()`` or when garbage collected (``weakref.finalize``),
so dropped worlds leave nothing behind and many worlds can share a process.

Compiling a model while a Python callback is set fails in MuJoCo; :func:`mjrace.mjutil.compile_spec`
and :func:`mjrace.mjutil.suspended` clear it around the compile and restore it after.

The driver's inputs come from ``data.ctrl``, the controls of each car's two forceless
actuators (:mod:`mjrace.vehicle.car_mjcf`), so whatever writes ``ctrl`` (the World, the MuJoCo
viewer, a plain ``mj_step`` loop, ``mujoco.rollout``) drives the cars.

Speed: the forces are computed in scalar :mod:`math` on Python floats, read from and written
to MjData's memory with precompiled :class:`struct.Struct` (body axes from ``xmat``); the
generalized forces of all cars are written into ``qfrc_applied`` in one ``pack_into``. numpy on these 3-element problems costs several times
more (measured in ``bench/car.py`` and docs/vehicle.md).
"""

from __future__ import annotations

import math
import struct
import warnings
import weakref
from collections.abc import Sequence

import mujoco

from mjrace.vehicle.car_mjcf import CTRL_RANGE
from mjrace.vehicle.dynamics import Coeffs, body_forces

_CTRL_LO, _CTRL_HI = CTRL_RANGE

#: Registered force models by ``id()`` of their ``MjData``.
_REGISTRY: dict[int, TireForces] = {}
#: ``id()`` of the model of each registered data (by data key), and how many data each model
#: has registered: stepping such a model with another ``MjData`` warns, once per model.
_MODEL_OF: dict[int, int] = {}
_MODELS: dict[int, int] = {}
_WARNED: set[int] = set()


class TireForces:
    """Tire forces of every car of one ``MjData``: state from qvel/xmat, the driver's inputs
    from ``ctrl``, forces to qfrc_applied.

    Car ``i``'s inputs are the controls of its two actuators (:mod:`mjrace.vehicle.car_mjcf`),
    ``ctrl[ctrl_adr[i]]`` = throttle ``d`` and ``ctrl[ctrl_adr[i] + 1]`` = steering normalised by
    ``delta_max[i]`` (the callback multiplies). Whoever steps the data sets them: the World each
    control step, or any MuJoCo tool that writes ``data.ctrl``. They are clamped to
    :data:`~mjrace.vehicle.car_mjcf.CTRL_RANGE` here (MuJoCo clamps only its own copy, and
    ``mjDSBL_CLAMPCTRL`` does not switch this off); a non-finite control counts as 0, as
    MuJoCo's actuators treat it (with its ``mjWARN_BADCTRL``). ``coeffs[i]`` is the car's
    :func:`~mjrace.vehicle.dynamics.model_coeffs` tuple (swap it to change the tire scale
    without a recompile).

    The cars' free joints form one contiguous block of dofs, their bodies one contiguous block
    of ``xmat`` rows and their actuators one block of ``ctrl``, so one precompiled
    :class:`struct.Struct` reads each block and one writes every car's generalized force,
    straight from and into MjData's memory (byte views of the arrays). That is about 1.3 us
    cheaper per call for two cars than ``tolist()`` and a numpy slice assignment (bench/car.py).
    """

    __slots__ = ("data", "body_ids", "dof_adr", "ctrl_adr", "delta_max", "coeffs", "_lo", "_hi",
                 "_rows", "_dofs", "_read_x", "_read_u", "_buf_v", "_buf_x", "_buf_f", "_buf_u",
                 "_off_dof", "_off_x", "_off_u", "__weakref__")  # fmt: skip

    def __init__(
        self,
        data: mujoco.MjData,
        body_ids: Sequence[int],
        dof_adr: Sequence[int],
        coeffs: Sequence[Coeffs],
        ctrl_adr: Sequence[int],
        delta_max: Sequence[float],
    ) -> None:
        self.data = data
        self.body_ids = [int(b) for b in body_ids]
        self.dof_adr = [int(a) for a in dof_adr]
        self.ctrl_adr = [int(a) for a in ctrl_adr]
        self.delta_max = [float(x) for x in delta_max]
        n = len(self.body_ids)
        if not (len(coeffs) == len(self.dof_adr) == len(self.ctrl_adr) == len(self.delta_max) == n):
            raise ValueError("one body id, dof address, coefficient tuple, ctrl address and "
                             "steering limit per car")  # fmt: skip
        self.coeffs = list(coeffs)
        # all cars' dofs form one contiguous block when the cars are the model's free bodies
        self._lo = min(self.dof_adr)
        self._hi = max(self.dof_adr) + 6
        if self._hi - self._lo != 6 * len(self.dof_adr):
            raise ValueError("car dofs must be contiguous free joints")
        u_lo = min(self.ctrl_adr)
        if sorted(a - u_lo for a in self.ctrl_adr) != list(range(0, 2 * n, 2)):
            raise ValueError("car controls must be one contiguous block, two per car")
        if u_lo < 0 or u_lo + 2 * n > data.ctrl.size:
            raise ValueError(f"car controls {u_lo}..{u_lo + 2 * n - 1} outside ctrl of size "
                             f"{data.ctrl.size}")  # fmt: skip
        first, last = min(self.body_ids), max(self.body_ids)
        # per car: (start of its 9 xmat entries, start of its 6 qvel entries, start of its 2
        # controls) in the read blocks
        self._rows = [
            (9 * (b - first), a - self._lo, u - u_lo)
            for b, a, u in zip(self.body_ids, self.dof_adr, self.ctrl_adr)
        ]
        nv = self._hi - self._lo
        item = data.qvel.itemsize
        self._dofs = struct.Struct(f"{nv}d")  # the cars' block of qvel, and of qfrc_applied
        self._read_x = struct.Struct(f"{9 * (last - first + 1)}d")
        self._read_u = struct.Struct(f"{2 * n}d")
        self._buf_v = memoryview(data.qvel).cast("B")
        self._buf_x = memoryview(data.xmat).cast("B")
        self._buf_f = memoryview(data.qfrc_applied).cast("B")
        self._buf_u = memoryview(data.ctrl).cast("B")
        self._off_dof = self._lo * item
        self._off_x = 9 * first * item
        self._off_u = u_lo * item

    @property
    def inputs(self) -> list[tuple[float, float]]:
        """Car ``i``'s ``(d, delta)`` (throttle, steering in rad) as the callback applies them
        now: ``ctrl`` clamped, steering times ``delta_max``. Read-only: write ``data.ctrl``."""
        u = self._read_u.unpack_from(self._buf_u, self._off_u)
        return [(_clamp(u[k]), _clamp(u[k + 1]) * dm)
                for (_, _, k), dm in zip(self._rows, self.delta_max)]  # fmt: skip

    def __call__(self) -> None:
        # Inside mj_step the callback runs after the position and velocity stages, so xmat
        # (body orientation) is that of the current qpos.
        xm = self._read_x.unpack_from(self._buf_x, self._off_x)
        qv = self._dofs.unpack_from(self._buf_v, self._off_dof)
        u = self._read_u.unpack_from(self._buf_u, self._off_u)
        out: list[float] = []
        for (r, b, k), c, dm in zip(self._rows, self.coeffs, self.delta_max):
            d, s = u[k], u[k + 1]
            if not (_CTRL_LO <= d <= _CTRL_HI):  # in range (always from the World): one test
                d = _clamp(d)
            if not (_CTRL_LO <= s <= _CTRL_HI):
                s = _clamp(s)
            # body x and y axes in the world frame: columns 0 and 1 of the row-major xmat
            exx, eyx, _, exy, eyy, _, exz, eyz, _ = xm[r : r + 9]
            v0, v1, v2 = qv[b], qv[b + 1], qv[b + 2]
            vx = exx * v0 + exy * v1 + exz * v2
            vy = eyx * v0 + eyy * v1 + eyz * v2
            fx, fy, mz = body_forces(c, vx, vy, qv[b + 5], d, s * dm)
            out += (fx * exx + fy * eyx, fx * exy + fy * eyy, fx * exz + fy * eyz, 0.0, 0.0, mz)
        self._dofs.pack_into(self._buf_f, self._off_dof, *out)


def _clamp(x: float) -> float:
    """``x`` clamped to :data:`~mjrace.vehicle.car_mjcf.CTRL_RANGE`; NaN and inf give 0."""
    if not math.isfinite(x):
        return 0.0
    return _CTRL_HI if x > _CTRL_HI else (_CTRL_LO if x < _CTRL_LO else x)


class UnregisteredDataWarning(RuntimeWarning):
    """A World's model was stepped with an ``MjData`` that is not the World's own: MuJoCo runs
    it, but the cars get no tire forces (no horizontal force at all)."""


def _dispatch(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    forces = _REGISTRY.get(id(data))
    if forces is not None and forces.data is data:
        forces()
    elif id(model) in _MODELS and id(model) not in _WARNED:
        _WARNED.add(id(model))
        warnings.warn(
            "mjrace: a World's model is being stepped with an MjData that is not world.data, so "
            "its cars get no tire forces; step world.data (pass it to mujoco.rollout or "
            "mujoco.viewer) or World.attach(data) first (docs/vehicle.md)",
            UnregisteredDataWarning, stacklevel=2,
        )  # fmt: skip


def _install() -> None:
    if mujoco.get_mjcb_control() is not _dispatch:
        mujoco.set_mjcb_control(_dispatch)


def register(forces: TireForces, model: mujoco.MjModel | None = None) -> int:
    """Dispatch mj_step calls on ``forces.data`` to ``forces``; returns the key for
    :func:`unregister`. With ``model`` (the data's model), stepping that model with any other
    ``MjData`` warns once (:class:`UnregisteredDataWarning`)."""
    # Keyed by the Python object's id: the bindings pass the very MjData object being stepped,
    # and ``forces`` holds it, so the id cannot be reused while registered (cheaper than
    # reading ``_address``).
    key = id(forces.data)
    _REGISTRY[key] = forces
    if model is not None:
        _MODEL_OF[key] = id(model)
        _MODELS[id(model)] = _MODELS.get(id(model), 0) + 1
    _install()
    return key


def unregister(key: int, forces: TireForces | None = None) -> None:
    """Stop dispatching ``key`` (only if it still maps to ``forces`` when given)."""
    current = _REGISTRY.get(key)
    if current is not None and (forces is None or current is forces):
        del _REGISTRY[key]
        model = _MODEL_OF.pop(key, None)
        if model is not None:
            _MODELS[model] -= 1
            if not _MODELS[model]:
                del _MODELS[model]
                _WARNED.discard(model)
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
