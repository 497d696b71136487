"""The cars' inputs as MuJoCo actuators: ``data.ctrl`` drives the tire callback, so plain
``mujoco.mj_step`` loops and ``mujoco.rollout`` drive the cars exactly as ``World.step`` does,
and the actuators themselves add no force."""

from __future__ import annotations

import warnings

import mujoco
import numpy as np
import pytest
from mujoco import rollout

from mjrace import World
from mjrace.errors import ConfigError
from mjrace.sim.world import WorldOptions
from mjrace.vehicle import callback as cb
from mjrace.vehicle.car_mjcf import CTRL_RANGE

CARS = ["h2h", "orca", "formula"]  # different delta_max, so the steering scale is per car
#: moving start poses, apart: the dynamic (high speed) tire regime from the first step
POSES = [[0.0, 0.0, 0.0, 4.0], [0.0, -5.0, 0.5, 1.0], [0.0, -15.0, 0.0, 10.0]]
FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS


def _actions(n: int, n_cars: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(0.0, 0.15, size=(n, n_cars, 2)), axis=0).clip(-1.0, 1.0)


def _state(w: World) -> np.ndarray:
    out = np.empty(mujoco.mj_stateSize(w.model, FULL))
    mujoco.mj_getState(w.model, w.data, out, FULL)
    return out


@pytest.fixture()
def worlds():
    a, b = World(None, CARS), World(None, CARS)
    a.reset(poses=POSES)
    b.reset(poses=POSES)
    yield a, b
    a.close()
    b.close()


def test_two_forceless_actuators_per_car_in_ctrl_order() -> None:
    with World(None, CARS) as w:
        m = w.model
        assert m.nu == 2 * w.n_cars and m.na == 0
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, k) for k in range(m.nu)]
        assert names == [f"car{i}_{a}" for i in range(w.n_cars) for a in ("throttle", "steer")]
        assert w.ctrl_adr.tolist() == [0, 2, 4]
        assert np.array_equal(m.actuator_ctrlrange, np.tile(CTRL_RANGE, (m.nu, 1)))
        assert m.actuator_ctrllimited.all()
        assert (m.actuator_trntype == mujoco.mjtTrn.mjTRN_JOINT).all()
        joints = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"car{i}_free") for i in range(3)]
        assert m.actuator_trnid[:, 0].tolist() == [j for j in joints for _ in range(2)]
        assert (m.actuator_dyntype == mujoco.mjtDyn.mjDYN_NONE).all()
        for prm in (m.actuator_gainprm, m.actuator_biasprm, m.actuator_gear):
            assert not prm.any()


def test_world_step_writes_clipped_actions_to_ctrl_and_actuators_add_no_force(worlds) -> None:
    w, _ = worlds
    acts = np.array([[0.5, -0.25], [2.0, -3.0], [-1.0, 1.0]])
    w.step(acts)
    clipped = acts.clip(-1.0, 1.0)
    assert np.array_equal(w.data.ctrl.reshape(3, 2), clipped)
    assert np.array_equal(w.last_actions, clipped)
    delta_max = np.array([p.delta_max for p in w.cars])
    assert np.array_equal(
        np.array(w._forces.inputs), clipped * np.column_stack([[1, 1, 1], delta_max])
    )
    assert not w.data.actuator_force.any()
    assert not w.data.qfrc_actuator.any()  # exactly zero: the physics is the tire callback's
    assert w.data.qfrc_applied.any()  # ...which did apply forces
    w.reset()
    assert not w.data.ctrl.any()


def test_mj_step_on_ctrl_drives_the_cars_as_world_step(worlds) -> None:
    w, raw = worlds
    for a in _actions(60, 3):
        w.step(a)
        raw.data.ctrl[:] = a.ravel()
        mujoco.mj_step(raw.model, raw.data, nstep=raw.n_substeps)
    assert np.abs(_state(w) - _state(raw)).max() <= 1e-12
    assert np.linalg.norm(w.car_states()[:, :2] - np.array(POSES)[:, :2], axis=1).min() > 0.1


def test_out_of_range_and_non_finite_ctrl_are_clamped_and_zeroed(worlds) -> None:
    w, raw = worlds
    w.step([[1.0, -1.0], [0.0, 0.0], [0.0, 1.0]])
    raw.data.ctrl[:] = [7.0, -2.0, np.nan, np.inf, 0.0, 1.5]  # what MuJoCo tools may write
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mujoco.mj_step(raw.model, raw.data, nstep=raw.n_substeps)  # MuJoCo warns BADCTRL
    assert raw._forces.inputs[1] == (0.0, 0.0)
    assert np.abs(_state(w) - _state(raw)).max() <= 1e-12


def test_tire_scale_change_applies_to_plain_mj_step(worlds) -> None:
    w, raw = worlds
    for world in worlds:
        world.set_tire_scale(0.2)
    for a in _actions(30, 3, seed=1):
        w.step(a)
        raw.data.ctrl[:] = a.ravel()
        mujoco.mj_step(raw.model, raw.data, nstep=raw.n_substeps)
    assert np.abs(_state(w) - _state(raw)).max() <= 1e-12


def test_rollout_on_world_data_matches_stepping(worlds) -> None:
    w, ref = worlds
    acts = _actions(40, 3, seed=2)
    s0 = _state(w)
    warm = w.data.qacc_warmstart.copy()
    # one rollout step is one physics step: hold each action for n_substeps
    ctrl = np.repeat(acts.reshape(len(acts), -1), w.n_substeps, axis=0)
    states, _ = rollout.rollout(w.model, w.data, s0, ctrl[None], initial_warmstart=warm[None])
    stepped = []
    for a in acts:
        ref.step(a)
        stepped.append(_state(ref))
    got = states[0, w.n_substeps - 1 :: w.n_substeps]
    assert got.shape == (len(acts), s0.size)
    assert np.abs(got - np.array(stepped)).max() <= 1e-12


def test_rollout_on_a_foreign_data_warns_and_gets_no_tire_forces(worlds) -> None:
    w, _ = worlds
    s0 = _state(w)
    ctrl = np.tile([1.0, 1.0] * 3, (20, 1))
    other = mujoco.MjData(w.model)
    with pytest.warns(cb.UnregisteredDataWarning, match="world.data"):
        states, _ = rollout.rollout(w.model, other, s0, ctrl[None])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rollout.rollout(w.model, other, s0, ctrl[None])  # once per model, not every step
    # no horizontal force: full throttle and steering, yet the qvel of each car's plane motion
    # keeps its start value
    qvel = states[0, -1, 1 + w.model.nq : 1 + w.model.nq + w.model.nv].reshape(3, 6)
    assert np.allclose(qvel[:, :2], s0[1 + w.model.nq :][: w.model.nv].reshape(3, 6)[:, :2])


def test_disabling_actuation_is_refused() -> None:
    # MuJoCo skips mjcb_control under mjDSBL_ACTUATION: the cars would silently coast
    opts = WorldOptions(disable=WorldOptions().disable + ("mjDSBL_ACTUATION",))
    with pytest.raises(ConfigError, match="mjDSBL_ACTUATION.*no tire forces"):
        World(None, ["h2h"], options=opts)


def test_attached_data_run_parallel_rollouts_like_stepping(worlds) -> None:
    w, ref = worlds
    extra = mujoco.MjData(w.model)
    w.attach(extra)
    w.set_tire_scale(0.4)  # reaches the attached data too
    ref.set_tire_scale(0.4)
    s0 = _state(w)
    seqs = [_actions(25, 3, seed=k) for k in (3, 4)]
    ctrl = np.stack([np.repeat(a.reshape(len(a), -1), w.n_substeps, axis=0) for a in seqs])
    warm = np.tile(w.data.qacc_warmstart, (2, 1))
    states, _ = rollout.rollout(w.model, [w.data, extra], s0, ctrl, initial_warmstart=warm)
    for k, acts in enumerate(seqs):
        ref.reset(poses=POSES)
        for a in acts:
            ref.step(a)
        assert np.abs(states[k, -1] - _state(ref)).max() <= 1e-12
    assert np.abs(states[0, -1] - states[1, -1]).max() > 0.1  # two different runs


def test_attach_checks_its_data_and_close_releases_it() -> None:
    base = cb.registered_count()
    w, other = World(None, ["h2h"]), World(None, ["h2h"])
    d = mujoco.MjData(w.model)
    w.attach(d)
    w.attach(d)  # twice: once
    w.attach(w.data)  # the world's own: nothing to do
    assert cb.registered_count() == base + 3
    with pytest.raises(ConfigError, match="this world's model"):
        w.attach(mujoco.MjData(other.model))
    w.detach(d)
    assert cb.registered_count() == base + 2
    w.attach(d)
    w.close()
    other.close()
    assert cb.registered_count() == base
    with pytest.raises(ConfigError, match="closed"):
        w.attach(d)
