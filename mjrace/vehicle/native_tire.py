"""The tire callback as native code: numba compiles :func:`~mjrace.vehicle.dynamics.body_forces`
(the very same Python source) and a dispatcher that MuJoCo calls as a C function pointer.

``mujoco.set_mjcb_control`` accepts a ctypes function pointer and then calls it directly, with
no Python in between. The dispatcher receives the raw ``mjData*`` being stepped and looks it up
in a table of the registered data (:class:`NativeTable`): per entry the data's address, the
addresses of its ``xmat``, ``qvel``, ``ctrl`` and ``qfrc_applied`` arrays, the number of cars and
two small per-entry arrays (the cars' xmat/dof/ctrl offsets, and their coefficient tuples with
the steering limit). A data that is not in the table goes to a Python fallback (a ctypes
callback): the plain-Python :class:`~mjrace.vehicle.callback.TireForces` registered with the
``python`` backend, or the warning for a World's model stepped with a foreign ``MjData``.

The table lives behind a fixed block of memory (``NativeTable.head``: entry count, table
address) whose
address is compiled into the dispatcher, so that registering, unregistering and growing the
table need no recompile. The kernel is compiled with ``cache=True`` (numba's on-disk cache);
the dispatcher itself is compiled once per process (about 0.8 s) on the first native
registration.

Floating point: numba calls the same libm functions as CPython's :mod:`math` and does not fuse
or reorder operations (no ``fastmath``), so the forces agree bit for bit with the Python
reference (tests/test_native_tire.py).
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib.metadata
import importlib.util
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path

import numpy as np

from mjrace.errors import ConfigError
from mjrace.resources import cache_root
from mjrace.vehicle.dynamics import COEFF_NAMES

AVAILABLE = importlib.util.find_spec("numba") is not None
"""Whether the native backend can be used in this process (numba is installed; it is imported
only when the first native callback is compiled, so that importing mjrace stays quick)."""

#: Exported symbols of the ahead-of-time library (:mod:`mjrace.vehicle._tire_aot`).
_CONTROL, _HEAD, _FALLBACK = "mjrace_tire_control", "mjrace_tire_head", "mjrace_tire_fallback"
#: Seconds the build of the ahead-of-time library may take (numba's compile and the link).
BUILD_TIMEOUT_S = 300.0

#: Columns of a table row: data address, addresses of xmat, qvel, ctrl, qfrc_applied, number
#: of cars, addresses of the per-car int block and of the per-car float block, address of
#: sensordata.
ROW = 9
#: Per-car int block columns: start of the body's 9 xmat entries, first dof, first control,
#: first of the four support loads in sensordata (-1: no load sensitivity).
CAR_INTS = 4
#: Per-car float block columns: the coefficient tuple of :func:`body_forces`, then delta_max
#: and the static front and rear axle loads.
CAR_FLOATS = len(COEFF_NAMES) + 3
#: Initial number of table rows (the table doubles when full).
INITIAL_CAPACITY = 16

_N_COEFFS = len(COEFF_NAMES)


class NativeTable:
    """The registered data of the native dispatcher (one per process, made by :mod:`mjrace.vehicle.callback`)."""

    def __init__(self, fallback: Callable[[int, int], None]) -> None:
        #: [entry count, table address]: the one fixed address the dispatcher is compiled with
        self.head = np.zeros(2, dtype=np.int64)
        self._tables: list[np.ndarray] = []  # every table ever used (never freed: see _grow)
        self._rows: dict[int, tuple[np.ndarray, np.ndarray, object]] = {}  # by data address
        self._grow(INITIAL_CAPACITY)
        self._fallback_py = fallback
        self._fallback_c = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)(self._miss)
        self._callback: object | None = None
        self._lib: ctypes.CDLL | None = None

    def _miss(self, model_addr: int | None, data_addr: int | None) -> None:
        self._fallback_py(model_addr or 0, data_addr or 0)

    def _grow(self, capacity: int) -> None:
        new = np.zeros((capacity, ROW), dtype=np.int64)
        if self._tables:
            old = self._tables[-1]
            new[: len(old)] = old
        # the old table stays alive: a dispatcher running in another thread (mujoco.rollout)
        # may still read it
        self._tables.append(new)
        self.head[1] = new.ctypes.data

    @property
    def table(self) -> np.ndarray:
        return self._tables[-1]

    def __len__(self) -> int:
        return int(self.head[0])

    def callback(self, kind: str = "numba") -> object:
        """The ctypes function pointer to install with ``mujoco.set_mjcb_control``: the
        ahead-of-time library's (``kind="native"``, :func:`library`) or numba's JIT-compiled
        dispatcher (``"numba"``). Either serves every entry of the table (the same kernel), so
        the first one made is kept for the process."""
        if self._callback is None:
            if kind == "native":
                lib = load_library(library())
                ctypes.c_int64.in_dll(lib, _HEAD).value = self.head.ctypes.data
                ctypes.c_void_p.in_dll(lib, _FALLBACK).value = ctypes.cast(self._fallback_c, ctypes.c_void_p).value
                self._lib = lib  # keeps the library loaded
                self._callback = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)((_CONTROL, lib))
            else:
                # numba is imported (and the dispatcher compiled) only now: start-up time
                from mjrace.vehicle import _tire_jit

                self._callback = _tire_jit.compile_dispatcher(self.head.ctypes.data, self._fallback_c)
        return self._callback

    def add(self, data, ints: np.ndarray, prm: np.ndarray, owner: object) -> None:  # type: ignore[no-untyped-def]
        """Dispatch steps of ``data`` to the kernel with these per-car blocks (kept alive here)."""
        addr = int(data._address)
        self.remove(addr)
        n = len(self)
        if n == len(self.table):
            self._grow(2 * n)
        self.table[n] = (
            addr, data.xmat.ctypes.data, data.qvel.ctypes.data, data.ctrl.ctypes.data,
            data.qfrc_applied.ctypes.data, ints.shape[0], ints.ctypes.data, prm.ctypes.data,
            data.sensordata.ctypes.data,
        )  # fmt: skip
        self._rows[addr] = (ints, prm, owner)
        self.head[0] = n + 1

    def remove(self, addr: int) -> None:
        """Stop dispatching the data at ``addr`` (no-op when absent)."""
        if addr not in self._rows:
            return
        tab, n = self.table, len(self)
        j = int(np.flatnonzero(tab[:n, 0] == addr)[0])
        tab[j] = tab[n - 1]  # move the last row into the hole, then shrink
        tab[n - 1] = 0
        self.head[0] = n - 1
        del self._rows[addr]


def car_blocks(xmat_rows: list[int], dof_adr: list[int], ctrl_adr: list[int],
               coeffs: list[tuple[float, ...]], delta_max: list[float],
               load_adr: list[int] | None = None,
               static_loads: list[tuple[float, float]] | None = None) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The per-car int and float blocks of one table entry."""
    n = len(xmat_rows)
    loads = [-1] * n if load_adr is None else load_adr
    ints = np.array([(9 * b, a, u, ld) for b, a, u, ld in zip(xmat_rows, dof_adr, ctrl_adr, loads)],
                    dtype=np.int64).reshape(-1, CAR_INTS)  # fmt: skip
    prm = np.zeros((len(ints), CAR_FLOATS))
    set_coeffs(prm, coeffs, delta_max)
    prm[:, _N_COEFFS + 1 :] = [(1.0, 1.0)] * n if static_loads is None else static_loads
    return ints, prm


def set_coeffs(prm: np.ndarray, coeffs: list[tuple[float, ...]], delta_max: list[float]) -> None:
    """Write each car's coefficient tuple and steering limit into its row of ``prm``."""
    for i, (c, dm) in enumerate(zip(coeffs, delta_max)):
        if len(c) != _N_COEFFS:
            raise ValueError(f"coefficient tuple of {len(c)} entries, expected {_N_COEFFS}")
        prm[i, :_N_COEFFS] = c
        prm[i, _N_COEFFS] = dm


# ---------------------------------------------------------------------- ahead-of-time library
def can_build() -> bool:
    """Whether :func:`library` can build the ahead-of-time library here (numba and llvmlite
    importable, a C compiler ``cc`` on the PATH), or finds it already built."""
    path = library_path()
    if path is not None and path.exists():
        return True
    return AVAILABLE and shutil.which("cc") is not None and path is not None


@lru_cache(maxsize=1)
def _build_key() -> str:
    """Hash of everything the library is made from: the kernel's Python source, the builder, the
    numba and llvmlite versions, the interpreter and the machine."""
    here = Path(__file__).parent
    h = hashlib.sha256()
    for name in ("dynamics.py", "_tire_jit.py", "_tire_aot.py", "native_tire.py", "car_mjcf.py"):
        h.update(name.encode())
        h.update((here / name).read_bytes())
    for dist in ("numba", "llvmlite"):
        try:
            h.update(f"{dist}={importlib.metadata.version(dist)}".encode())
        except importlib.metadata.PackageNotFoundError:
            h.update(f"{dist}=none".encode())
    h.update(f"{sys.version}|{platform.machine()}|{platform.system()}".encode())
    return h.hexdigest()[:24]


def library_path() -> Path | None:
    """Where the ahead-of-time library of this code is kept (None when caching is off)."""
    root = cache_root()
    return None if root is None else root / "native" / f"mjrace_tire-{_build_key()}.so"


def library() -> Path:
    """The ahead-of-time tire library, built first when it is not there yet.

    The build runs ``python -m mjrace.vehicle._tire_aot`` in a subprocess (numba's memory never
    enters this process), writes to a temporary file and renames it into place, so processes
    building at the same time do not see half a file. Raises :class:`ConfigError` naming the
    reason when it cannot be built."""
    path = library_path()
    if path is None:
        raise ConfigError("the native tire backend keeps its library in mjrace's cache, which "
                          "MJRACE_CACHE=0 switches off (use tire_backend='numba' or 'python')")  # fmt: skip
    if path.exists():
        return path
    if not AVAILABLE:
        raise ConfigError("building the native tire library needs numba (pip install numba)")
    if shutil.which("cc") is None:
        raise ConfigError("building the native tire library needs a C compiler 'cc' to link it")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".so.tmp")
    os.close(fd)
    try:
        res = subprocess.run([sys.executable, "-m", "mjrace.vehicle._tire_aot", tmp],
                             capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)  # fmt: skip
        if res.returncode != 0:
            tail = (res.stderr or res.stdout).strip().splitlines()[-5:]
            raise ConfigError("building the native tire library failed: " + " | ".join(tail))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def load_library(path: Path) -> ctypes.CDLL:
    """``dlopen`` the library; a damaged file is built again once."""
    try:
        return ctypes.CDLL(str(path))
    except OSError:
        path.unlink(missing_ok=True)
        return ctypes.CDLL(str(library()))
