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

Backends: :class:`TireForces` is the plain-Python reference. :class:`NativeTireForces` computes
the same forces in native code compiled by numba from the same Python
(:mod:`mjrace.vehicle.native_tire`): ``native``, a small shared library built ahead of time once
per machine and code version (numba runs in a subprocess, the racing process only loads the
library), or ``numba``, compiled in this process (numba's ~115 MB stay resident). While one is
registered the process-global callback is a C function pointer that finds the data in a native
table, and data registered with the Python backend (or the warning for a foreign ``MjData``) are
served from there through a ctypes fallback. :func:`resolve_backend` picks the backend by name.
"""

from __future__ import annotations

import math
import os
import struct
import warnings
import weakref
from collections.abc import Sequence

import mujoco

from mjrace.errors import ConfigError
from mjrace.vehicle import native_tire
from mjrace.vehicle.car_mjcf import CTRL_RANGE
from mjrace.vehicle.dynamics import Coeffs, body_forces

_CTRL_LO, _CTRL_HI = CTRL_RANGE

#: Registered Python force models by ``id()`` of their ``MjData`` (and by its address, for
#: the native dispatcher's fallback).
_REGISTRY: dict[int, TireForces] = {}
_BY_ADDR: dict[int, TireForces] = {}
#: Registered native force models by ``id()`` of their ``MjData``.
_NATIVE: dict[int, NativeTireForces] = {}
#: address of the model of each registered data (by data key), and how many data each model
#: has registered: stepping such a model with another ``MjData`` warns, once per model.
_MODEL_OF: dict[int, int] = {}
_MODELS: dict[int, int] = {}
_WARNED: set[int] = set()

BACKENDS = ("python", "numba", "native")
"""Tire-force backends: the plain-Python reference, its numba JIT-compiled twin, and the same
compiled ahead of time into a shared library (:func:`mjrace.vehicle.native_tire.library`)."""
#: Environment variable that picks the backend of ``"auto"`` (``python`` or ``numba``).
BACKEND_ENV = "MJRACE_TIRE_BACKEND"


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
                 "_off_dof", "_off_x", "_off_u", "load_adr", "static_loads", "_loads",
                 "__weakref__")  # fmt: skip

    def __init__(
        self,
        data: mujoco.MjData,
        body_ids: Sequence[int],
        dof_adr: Sequence[int],
        coeffs: Sequence[Coeffs],
        ctrl_adr: Sequence[int],
        delta_max: Sequence[float],
        load_adr: Sequence[int] | None = None,
        static_loads: Sequence[tuple[float, float]] | None = None,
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
        #: load sensitivity: per car the first ``sensordata`` index of its four support loads
        #: (front left, front right, rear left, rear right), or -1 for eq. 2 as printed
        self.load_adr = [-1] * n if load_adr is None else [int(a) for a in load_adr]
        #: per car the static (flat-ground) normal load of its front and rear axle (N)
        self.static_loads = [(1.0, 1.0)] * n if static_loads is None else [(float(f), float(r)) for f, r in static_loads]
        if len(self.load_adr) != n or len(self.static_loads) != n:
            raise ValueError("one load address and one static load pair per car")
        if any(a >= 0 and a + 4 > data.sensordata.size for a in self.load_adr):
            raise ValueError(f"load sensors {self.load_adr} outside sensordata of size {data.sensordata.size}")
        self._loads = any(a >= 0 for a in self.load_adr)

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
        sd = self.data.sensordata if self._loads else None
        for j, ((r, b, k), c, dm) in enumerate(zip(self._rows, self.coeffs, self.delta_max)):
            if sd is not None and self.load_adr[j] >= 0:
                c = loaded_coeffs(c, sd, self.load_adr[j], self.static_loads[j])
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


def loaded_coeffs(c: Coeffs, sensordata, adr: int, static: tuple[float, float]) -> Coeffs:  # type: ignore[no-untyped-def]
    """``c`` with the Pacejka peaks scaled by the axles' loads: ``D_f`` by the front supports'
    normal force over the static front load, ``D_r`` likewise (the touch sensors of the last
    physics step: a wheel in the air grips nothing, a compressed one more)."""
    kf = (float(sensordata[adr]) + float(sensordata[adr + 1])) / static[0]
    kr = (float(sensordata[adr + 2]) + float(sensordata[adr + 3])) / static[1]
    return c[:6] + (c[6] * kf,) + c[7:9] + (c[9] * kr,) + c[10:]


def _clamp(x: float) -> float:
    """``x`` clamped to :data:`~mjrace.vehicle.car_mjcf.CTRL_RANGE`; NaN and inf give 0."""
    if not math.isfinite(x):
        return 0.0
    return _CTRL_HI if x > _CTRL_HI else (_CTRL_LO if x < _CTRL_LO else x)


def _forward(name: str) -> property:
    """A read-only property of :class:`NativeTireForces` that reads its reference's ``name``."""
    return property(lambda self: getattr(self.reference, name),
                    doc=f"The reference :class:`TireForces`' ``{name}``.")  # fmt: skip


class NativeTireForces:
    """The forces of :class:`TireForces`, computed by native code inside ``mj_step``.

    Same constructor and attributes as :class:`TireForces` (it keeps one as its reference:
    :attr:`reference`); calling it runs the Python reference. Setting :attr:`coeffs` updates
    the native table at once (no recompile)."""

    __slots__ = ("reference", "ints", "prm", "kind", "__weakref__")

    def __init__(
        self,
        data: mujoco.MjData,
        body_ids: Sequence[int],
        dof_adr: Sequence[int],
        coeffs: Sequence[Coeffs],
        ctrl_adr: Sequence[int],
        delta_max: Sequence[float],
        load_adr: Sequence[int] | None = None,
        static_loads: Sequence[tuple[float, float]] | None = None,
        kind: str = "numba",
    ) -> None:
        if kind == "numba" and not native_tire.AVAILABLE:
            raise ConfigError("the numba tire backend needs numba (pip install numba)")
        #: ``"native"`` (the ahead-of-time library) or ``"numba"`` (compiled in this process)
        self.kind = kind
        self.reference = TireForces(data, body_ids, dof_adr, coeffs, ctrl_adr, delta_max,
                                    load_adr, static_loads)  # fmt: skip
        r = self.reference
        self.ints, self.prm = native_tire.car_blocks(
            r.body_ids, r.dof_adr, r.ctrl_adr, r.coeffs, r.delta_max, r.load_adr, r.static_loads
        )

    # read through to the reference (the same car layout)
    data = _forward("data")
    body_ids = _forward("body_ids")
    dof_adr = _forward("dof_adr")
    ctrl_adr = _forward("ctrl_adr")
    delta_max = _forward("delta_max")
    inputs = _forward("inputs")
    load_adr = _forward("load_adr")
    static_loads = _forward("static_loads")

    @property
    def coeffs(self) -> list[Coeffs]:
        return self.reference.coeffs

    @coeffs.setter
    def coeffs(self, value: Sequence[Coeffs]) -> None:
        native_tire.set_coeffs(self.prm, list(value), self.reference.delta_max)
        self.reference.coeffs = list(value)

    def __call__(self) -> None:
        self.reference()


AnyTireForces = TireForces | NativeTireForces


def resolve_backend(name: str = "auto") -> str:
    """``"python"``, ``"numba"`` or ``"native"`` for ``name``.

    ``"auto"`` is :data:`BACKEND_ENV` when set, else ``native`` where its library is built or can
    be built (numba installed and a C compiler ``cc``: :func:`mjrace.vehicle.native_tire.can_build`),
    else ``python``; a failed build warns once and falls back to ``python``. Both native
    backends give the Python reference's forces to the last bit; ``native`` keeps numba out of
    the process (``numba`` costs ~115 MB of RSS per process), for a tire callback at about
    1.0x instead of 0.65x the bare ``mj_step`` rate on a race track."""
    explicit = name != "auto"
    if name == "auto":
        name = os.environ.get(BACKEND_ENV, "")
        explicit = bool(name)
        name = name or ("native" if native_tire.can_build() else "python")
    if name not in BACKENDS:
        raise ConfigError(f"unknown tire backend {name!r}; valid: 'auto', "
                          + ", ".join(repr(b) for b in BACKENDS))  # fmt: skip
    if name == "numba" and not native_tire.AVAILABLE:
        raise ConfigError("tire backend 'numba' needs numba, which does not import here "
                          "(pip install numba, or use tire_backend='python')")  # fmt: skip
    if name == "native":
        try:
            native_tire.library()
        except ConfigError as exc:
            if explicit:
                raise
            _warn_native_once(str(exc))
            return "python"
    return name


_NATIVE_FAILED: list[str] = []


def _warn_native_once(reason: str) -> None:
    if not _NATIVE_FAILED:
        _NATIVE_FAILED.append(reason)
        warnings.warn(f"mjrace: {reason}; the tire forces run in plain Python (set "
                      f"{BACKEND_ENV}=python to silence this)", RuntimeWarning, stacklevel=3)  # fmt: skip


def make_tire_forces(backend: str, *args, **kwargs) -> AnyTireForces:  # type: ignore[no-untyped-def]
    """:class:`TireForces` or :class:`NativeTireForces` by :func:`resolve_backend` name."""
    kind = resolve_backend(backend)
    if kind == "python":
        return TireForces(*args, **kwargs)
    return NativeTireForces(*args, **{**kwargs, "kind": kind})


class UnregisteredDataWarning(RuntimeWarning):
    """A World's model was stepped with an ``MjData`` that is not the World's own: MuJoCo runs
    it, but the cars get no tire forces (no horizontal force at all)."""


def _dispatch(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    forces = _REGISTRY.get(id(data))
    if forces is not None and forces.data is data:
        forces()
    else:
        _missed(model._address)


def _missed(model_addr: int) -> None:
    if model_addr in _MODELS and model_addr not in _WARNED:
        _WARNED.add(model_addr)
        warnings.warn(
            "mjrace: a World's model is being stepped with an MjData that is not world.data, so "
            "its cars get no tire forces; step world.data (pass it to mujoco.rollout or "
            "mujoco.viewer) or World.attach(data) first (docs/vehicle.md)",
            UnregisteredDataWarning, stacklevel=2,
        )  # fmt: skip


def _native_fallback(model_addr: int, data_addr: int) -> None:
    """What the native dispatcher calls for a data not in its table."""
    forces = _BY_ADDR.get(data_addr)
    if forces is not None:
        forces()
    else:
        _missed(model_addr)


_TABLE: native_tire.NativeTable | None = None


def _table() -> native_tire.NativeTable:
    global _TABLE
    if _TABLE is None:
        _TABLE = native_tire.NativeTable(_native_fallback)
    return _TABLE


def prepare(backend: str = "auto") -> None:
    """Make the native dispatcher now when ``backend`` resolves to a native backend (no-op for
    python): build or load the ahead-of-time library, or import numba and compile. Call it
    before forking worker processes: they then inherit the dispatcher (and, for ``numba``, share
    numba's memory with the parent instead of each importing numba, ~115 MB of private pages,
    and compiling, ~0.8 s)."""
    kind = resolve_backend(backend)
    if kind != "python":
        _table().callback(kind)


def dispatcher() -> object | None:
    """The callback mjrace installs now: the native dispatcher while a :class:`NativeTireForces`
    is registered, else :func:`_dispatch` while a :class:`TireForces` is, else None."""
    if _NATIVE:
        return _table().callback(next(iter(_NATIVE.values())).kind)
    return _dispatch if _REGISTRY else None


def _install() -> None:
    want = dispatcher()
    if mujoco.get_mjcb_control() is not want:
        mujoco.set_mjcb_control(want)


def register(forces: AnyTireForces, model: mujoco.MjModel | None = None) -> int:
    """Dispatch mj_step calls on ``forces.data`` to ``forces``; returns the key for
    :func:`unregister`. With ``model`` (the data's model), stepping that model with any other
    ``MjData`` warns once (:class:`UnregisteredDataWarning`)."""
    # Keyed by the Python object's id: the bindings pass the very MjData object being stepped,
    # and ``forces`` holds it, so the id cannot be reused while registered (cheaper than
    # reading ``_address``).
    key = id(forces.data)
    unregister(key)  # one backend per data
    if isinstance(forces, NativeTireForces):
        _table().add(forces.data, forces.ints, forces.prm, forces)
        _NATIVE[key] = forces
    else:
        _REGISTRY[key] = forces
        _BY_ADDR[forces.data._address] = forces
    if model is not None:
        _MODEL_OF[key] = model._address
        _MODELS[model._address] = _MODELS.get(model._address, 0) + 1
    _install()
    return key


def unregister(key: int, forces: AnyTireForces | None = None) -> None:
    """Stop dispatching ``key`` (only if it still maps to ``forces`` when given)."""
    current: AnyTireForces | None = _REGISTRY.get(key) or _NATIVE.get(key)
    if current is not None and (forces is None or current is forces):
        if isinstance(current, NativeTireForces):
            del _NATIVE[key]
            _table().remove(current.data._address)
        else:
            del _REGISTRY[key]
            _BY_ADDR.pop(current.data._address, None)
        model = _MODEL_OF.pop(key, None)
        if model is not None:
            _MODELS[model] -= 1
            if not _MODELS[model]:
                del _MODELS[model]
                _WARNED.discard(model)
    installed = mujoco.get_mjcb_control()
    if installed is _dispatch or (_TABLE is not None and installed is _TABLE._callback):
        # Switch to the dispatcher still needed; none when no world is left, so that plain
        # compiles work again.
        _install()


def finalizer(owner: object, key: int, forces: AnyTireForces) -> weakref.finalize:
    """Unregister ``forces`` when ``owner`` is garbage collected (or the finalizer is called)."""
    ref = weakref.ref(forces)

    def _drop(key: int = key) -> None:
        f = ref()
        unregister(key, f)

    return weakref.finalize(owner, _drop)


def registered_count() -> int:
    """How many MjData have tire forces registered (for leak tests)."""
    return len(_REGISTRY) + len(_NATIVE)
