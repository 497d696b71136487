"""The numba tire backend against the plain-Python reference: same forces, same rollouts, and
the dispatch rules (many worlds, both backends in one process, growth, the env variable)."""

from __future__ import annotations

import gc

import mujoco
import numpy as np
import pytest

from mjrace import World
from mjrace.errors import ConfigError
from mjrace.sim.world import WorldOptions
from mjrace.tracks.registry import get_track
from mjrace.vehicle import callback as cb
from mjrace.vehicle import native_tire

pytestmark = pytest.mark.skipif(not native_tire.AVAILABLE, reason="numba is not installed")

PY = WorldOptions(tire_backend="python")
NB = WorldOptions(tire_backend="numba")
NATIVE = WorldOptions(tire_backend="native")


def _controls(n: int, cars: int, seed: int) -> np.ndarray:
    """Throttle and steering over and beyond the range, reversing, a few NaN and inf."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(-1.3, 1.3, (n, cars, 2))
    u[: n // 4, :, 0] = -0.8  # reverse first: the low-speed blend and vx < 0
    u[rng.random((n, cars, 2)) < 0.02] = np.nan
    u[rng.random((n, cars, 2)) < 0.01] = np.inf
    return u


def _drive_raw(world: World, controls: np.ndarray, t_s_at: int = -1) -> np.ndarray:
    """Write ``data.ctrl`` directly (no World validation) and ``mj_step``; qpos/qvel per step."""
    m, d = world.model, world.data
    out = []
    for k, u in enumerate(controls):
        if k == t_s_at:
            world.set_tire_scale(0.3)
        for i, a in enumerate(world.ctrl_adr):
            d.ctrl[a : a + 2] = u[i]
        for _ in range(world.n_substeps):
            mujoco.mj_step(m, d)
        out.append(np.concatenate([d.qpos, d.qvel, d.qfrc_applied]))
    return np.array(out)


def test_numba_and_native_rollouts_equal_python_reference_on_a_track() -> None:
    track = get_track("oval")
    runs = {}
    for name, opts in (("python", PY), ("numba", NB), ("native", NATIVE)):
        with World(track, ["h2h", "h2h"], options=opts) as w:
            assert isinstance(w._forces, cb.NativeTireForces) == (name != "python")
            w.reset(seed=3)
            runs[name] = _drive_raw(w, _controls(300, 2, seed=1), t_s_at=150)
    assert np.isfinite(runs["python"]).all()
    assert np.abs(runs["python"][-1] - runs["python"][0]).max() > 1.0  # it did move
    assert np.abs(runs["numba"] - runs["python"]).max() <= 1e-9
    # the library runs the same operations through the same libm: the same bits
    assert np.array_equal(runs["native"], runs["python"])


def test_native_forces_equal_the_reference_call_for_call() -> None:
    with World(None, ["h2h", "formula"], options=NB) as w:
        rng = np.random.default_rng(0)
        d = w.data
        for _ in range(200):
            d.qvel[:] = rng.normal(0, 8, d.qvel.shape)
            d.ctrl[:] = rng.uniform(-1.5, 1.5, d.ctrl.shape)
            mujoco.mj_forward(w.model, d)  # runs the native callback
            native = d.qfrc_applied.copy()
            d.qfrc_applied[:] = 0.0
            w._forces.reference()  # the Python reference on the same state
            assert np.abs(native - d.qfrc_applied).max() <= 1e-9 * (1 + np.abs(native).max())
            assert np.abs(native).max() > 0


def test_both_backends_in_one_process_each_get_their_forces() -> None:
    ctrl = _controls(60, 1, seed=5)
    alone = []
    for opts in (PY, NB):
        with World(None, ["h2h"], options=opts) as w:
            w.reset(poses=[[0, 0, 0, 3.0]])
            alone.append(_drive_raw(w, ctrl))
    assert np.array_equal(alone[0], alone[1])
    a, b = World(None, ["h2h"], options=PY), World(None, ["h2h"], options=NB)
    assert mujoco.get_mjcb_control() is cb.dispatcher() is not cb._dispatch  # native installed
    for w in (a, b):
        w.reset(poses=[[0, 0, 0, 3.0]])
    ra, rb = [], []
    for u in ctrl:  # interleaved: the python world is served through the native fallback
        ra.append(_drive_raw(a, u[None])[0])
        rb.append(_drive_raw(b, u[None])[0])
    assert np.array_equal(np.array(ra), alone[0]) and np.array_equal(np.array(rb), alone[0])
    b.close()
    if not cb._NATIVE:  # no native world left (other tests may hold some): back to Python
        assert mujoco.get_mjcb_control() is cb._dispatch
    a.close()


def test_many_native_worlds_grow_the_table_and_release_it() -> None:
    gc.collect()
    base = cb.registered_count()
    worlds = [World(None, ["h2h"], options=NB) for _ in range(native_tire.INITIAL_CAPACITY + 3)]
    for w in worlds:
        w.reset(poses=[[0, 0, 0, 2.0]])
        w.step([[1.0, 0.0]])
        assert w.car_states()[0, 3] > 2.1  # every world got its forces
    assert cb.registered_count() == base + len(worlds)
    del worlds, w
    gc.collect()
    assert cb.registered_count() == base
    assert len(cb._table()) == len(cb._NATIVE)


def test_backend_names_and_env_variable(monkeypatch) -> None:
    with pytest.raises(ConfigError, match="unknown tire backend 'cuda'"):
        WorldOptions(tire_backend="cuda")
    monkeypatch.setenv(cb.BACKEND_ENV, "numba")
    assert cb.resolve_backend("auto") == "numba"
    with World(None, ["h2h"]) as w:
        assert type(w._forces) is cb.NativeTireForces
    monkeypatch.setenv(cb.BACKEND_ENV, "fortran")
    with pytest.raises(ConfigError, match="unknown tire backend 'fortran'"):
        World(None, ["h2h"])
    monkeypatch.delenv(cb.BACKEND_ENV)
    # the default: the ahead-of-time library where it can be built (numba and cc are here)
    assert native_tire.can_build() and cb.resolve_backend("auto") == "native"
    with World(None, ["h2h"]) as w:
        assert type(w._forces) is cb.NativeTireForces and w._forces.kind == "native"
    monkeypatch.setenv(cb.BACKEND_ENV, "python")
    with World(None, ["h2h"]) as w:
        assert type(w._forces) is cb.TireForces


def test_native_library_without_cache_or_compiler_is_a_clear_error_or_python(tmp_path, monkeypatch) -> None:
    import shutil

    monkeypatch.setenv("MJRACE_CACHE", "0")
    with pytest.raises(ConfigError, match="MJRACE_CACHE=0"):
        cb.resolve_backend("native")
    monkeypatch.delenv("MJRACE_CACHE")
    monkeypatch.setenv("MJRACE_CACHE_DIR", str(tmp_path))  # nothing built there
    monkeypatch.setattr(shutil, "which", lambda name: None)  # and no C compiler
    assert not native_tire.can_build()
    assert cb.resolve_backend("auto") == "python"
    with pytest.raises(ConfigError, match="C compiler"):
        cb.resolve_backend("native")


def test_damaged_native_library_is_built_again(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("MJRACE_CACHE_DIR", str(tmp_path))
    path = native_tire.library()
    assert path.exists() and path.parent == tmp_path / "native"
    path.write_bytes(b"not a library")
    lib = native_tire.load_library(path)
    assert hasattr(lib, "mjrace_tire_control")


def _run(code: str, backend: str) -> str:
    import os
    import subprocess
    import sys

    env = {**os.environ, cb.BACKEND_ENV: backend}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120, check=True)  # fmt: skip
    return out.stdout.strip()


def test_python_backend_never_imports_numba_and_prepare_compiles_before_fork() -> None:
    code = (
        "import sys, os\n"
        "from mjrace import World\n"
        "from mjrace.vehicle import callback as cb\n"
        "cb.prepare()\n"
        "print('numba' in sys.modules, cb._TABLE is not None and cb._TABLE._callback is not None)\n"
        "pid = os.fork()\n"
        "if pid == 0:\n"  # the child inherits the compiled dispatcher: no compile, forces apply
        "    w = World(None, ['h2h']); w.reset(poses=[[0, 0, 0, 2.0]]); w.step([[1.0, 0.0]])\n"
        "    os._exit(0 if w.car_states()[0, 3] > 2.1 else 3)\n"
        "print(os.waitpid(pid, 0)[1])\n"
    )
    assert _run(code, "python").split() == ["False", "False", "0"]
    assert _run(code, "numba").split() == ["True", "True", "0"]
    # the ahead-of-time library: native forces without numba in the process
    assert _run(code, "native").split() == ["False", "True", "0"]
