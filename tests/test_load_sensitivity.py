"""Load-sensitive tires (WorldOptions.load_sensitivity): the Pacejka peaks scaled by the normal
load on each axle's supports, on a crest, in a dip and in a banked corner."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from mjrace import World
from mjrace.sim.world import WorldOptions
from mjrace.tracks.generator import GeneratorConfig, generate_track
from mjrace.vehicle import native_tire
from mjrace.vehicle.callback import loaded_coeffs
from mjrace.vehicle.dynamics import body_forces


@pytest.fixture(scope="module")
def hilly():
    return generate_track(31, "cw", "moderate",
                          GeneratorConfig(elevation_amplitude_m=2.0, bank_max_rad=math.radians(6.0)))  # fmt: skip


def _where(track, kind: str) -> float:
    """Arc length of the sharpest crest, the deepest dip, or the corner banked most into the turn."""
    s = np.arange(0.0, track.length, 0.5)
    zpp = np.gradient(np.gradient(track.elevation(s), s), s)
    if kind == "crest":
        return float(s[np.argmin(zpp)])
    if kind == "dip":
        return float(s[np.argmax(zpp)])
    return float(s[np.argmax(-track.curvature(s) * np.sin(track.banking(s)))])


def _load_factors(w: World) -> tuple[float, float]:
    """Car 0's front and rear load over static, from its touch sensors."""
    f, r = w._forces.static_loads[0]
    a = w._forces.load_adr[0]
    sd = w.data.sensordata
    return (sd[a] + sd[a + 1]) / f, (sd[a + 2] + sd[a + 3]) / r


def _step_mean_load(w: World, action) -> np.ndarray:
    """One control step as :meth:`World.advance` makes it (the road planes placed, then the
    physics steps), returning car 0's front and rear load factors averaged over its physics
    steps: the planes are re-placed once per control step, so the road's curvature reaches
    the supports as an impulse at the first physics step of each."""
    w.set_inputs(action)
    w._road.place(w.data)
    loads = []
    for _ in range(w.n_substeps):
        mujoco.mj_step(w.model, w.data)
        loads.append(_load_factors(w))
    return np.mean(loads, axis=0)


def _arrive(w: World, track, s_target: float, v: float, back_m: float, steer: float) -> np.ndarray:
    """Reset ``back_m`` before ``s_target`` at speed ``v`` heading along the road, drive there
    with the steering held, and return the mean load factors of the last 0.1 s before it."""
    s0 = s_target - back_m
    x, y = track.xy(s0)
    w.reset(poses=[[x, y, float(track.heading(s0)), v]])
    recent: list[np.ndarray] = []
    for _ in range(200):
        recent = (recent + [_step_mean_load(w, [[0.2, steer]])])[-5:]
        s, _ = track.to_frenet(w.car_states()[:1, :2], s_hint=np.array([s0]))
        if track.progress_delta(float(np.ravel(s)[0]), s_target) >= 0:
            return np.mean(recent, axis=0)
    raise AssertionError("the car did not get there")


def test_off_by_default_and_no_sensors() -> None:
    assert WorldOptions().load_sensitivity is False
    with World(None, ["h2h"]) as w:
        assert w.model.nsensor == 0 and w._forces.load_adr == [-1]
    with World(None, ["h2h", "h2h"], options=WorldOptions(load_sensitivity=True)) as w:
        assert w.model.nsensor == 8
        w.reset()
        for _ in range(25):  # standing on flat ground: every axle at its static load
            w.step([[0.0, 0.0], [0.0, 0.0]])
        assert np.allclose(_load_factors(w), 1.0, atol=0.02)


def test_crest_dip_and_banked_corner_change_the_grip(hilly) -> None:
    w = World(hilly, ["h2h"], options=WorldOptions(load_sensitivity=True, tire_backend="python"))
    try:
        factors = {}
        for kind, v, steer in (("crest", 18.0, 0.0), ("dip", 18.0, 0.0), ("banked", 9.0, None)):
            s = _where(hilly, kind)
            if steer is None:  # follow the corner: the steering of its curvature
                p = w.cars[0]
                steer = math.atan(float(hilly.curvature(s)) * (p.l_f + p.l_r)) / p.delta_max
            factors[kind] = _arrive(w, hilly, s, v, 6.0, steer)
        # over the crest the road holds the car with g - v^2 / R_v, in the dip with more; in the
        # corner banked into the turn the banking adds v^2 kappa sin(bank)
        # (measured: 0.89-0.90 at 18.7 m/s, 1.13, 1.06 at 10 m/s; g - v^2 / R_v gives 0.87, 1.13)
        assert factors["crest"].max() < 0.94 and factors["dip"].min() > 1.07, factors
        assert factors["banked"].mean() > 1.03, factors
        # the peaks the callback applies are the static ones times the loads it reads (the
        # touch sensors of the last physics step: mj_forward runs the callback before it
        # computes them again)
        w.data.ctrl[w.ctrl_adr[0] + 1] = 0.6
        sd = w.data.sensordata.copy()
        kf, kr = _load_factors(w)
        mujoco.mj_forward(w.model, w.data)
        st = w.car_states()[0]
        c = w._forces.coeffs[0]
        loaded = loaded_coeffs(c, sd, w._forces.load_adr[0], w._forces.static_loads[0])
        assert loaded[6] == pytest.approx(c[6] * kf) and loaded[9] == pytest.approx(c[9] * kr)
        u = w._forces.inputs[0]
        expected = body_forces(loaded, st[3], st[4], st[5], u[0], u[1])
        plain = body_forces(c, st[3], st[4], st[5], u[0], u[1])
        xm = w.data.xmat[w.car_body_ids[0]].reshape(3, 3)
        f = w.data.qfrc_applied[w._dadr[0] : w._dadr[0] + 3]
        fy_body = float(xm[:, 1] @ f)
        assert fy_body == pytest.approx(expected[1], rel=1e-9) and abs(expected[1] - plain[1]) > 0.01
    finally:
        w.close()


@pytest.mark.skipif(not native_tire.AVAILABLE, reason="numba is not installed")
def test_native_load_sensitive_rollout_equals_the_python_reference(hilly) -> None:
    runs = {}
    for backend in ("python", "native"):
        opts = WorldOptions(load_sensitivity=True, tire_backend=backend)
        with World(hilly, ["h2h", "h2h"], options=opts) as w:
            w.reset(seed=2)
            rng = np.random.default_rng(4)
            rows = []
            for _ in range(150):
                w.step(rng.uniform(-1, 1, (2, 2)) * [0.8, 1.0] + [0.4, 0.0])
                rows.append(np.concatenate([w.data.qpos, w.data.qvel, w.data.qfrc_applied]))
            runs[backend] = np.array(rows)
    assert np.abs(runs["python"][-1] - runs["python"][0]).max() > 1.0
    assert np.array_equal(runs["native"], runs["python"])
    with World(hilly, ["h2h"], options=WorldOptions(tire_backend="python")) as w:
        assert mujoco.mj_name2id(w.model, mujoco.mjtObj.mjOBJ_SENSOR, "car0_load_fl") == -1


def test_the_option_reaches_the_environments() -> None:
    import gymnasium as gym

    import mjrace.envs  # noqa: F401 - registers the ids

    env = gym.make("mjrace/TimeTrial-v0", load_sensitivity=True)
    try:
        env.reset(seed=0)
        world = env.unwrapped.core.world
        assert world.options.load_sensitivity and world._forces.load_adr[0] >= 0
    finally:
        env.close()
