"""The road under the wheels of a 3-D track: tangent planes (mjrace.sim.road_contact)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from mjrace import World
from mjrace.errors import ConfigError
from mjrace.eval.race_runner import RaceSetup, agent_actions, prepare_race
from mjrace.sim.road_contact import quat_z_to, tilt_quat
from mjrace.sim.world import WorldOptions
from mjrace.tracks.generator import GeneratorConfig, generate_track
from mjrace.tracks.io import write_tum


@pytest.fixture(scope="module")
def hilly(tmp_path_factory):
    """A generated track with 2 m of elevation and up to 6 degrees of banking, as a CSV."""
    tr = generate_track(31, "cw", "moderate",
                        GeneratorConfig(elevation_amplitude_m=2.0, bank_max_rad=math.radians(6.0)))  # fmt: skip
    path = tmp_path_factory.mktemp("hilly") / "hilly.csv"
    write_tum(tr, path)
    return tr, str(path)


def _axle_loads(world) -> np.ndarray:
    """``(2,)`` normal force on car 0's front and rear supports over the static axle load."""
    m, d = world.model, world.data
    sup = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"car0_support_{t}"): k
           for k, t in enumerate(("fl", "fr", "rl", "rr"))}  # fmt: skip
    force = np.zeros(4)
    f6 = np.zeros(6)
    for j in range(d.ncon):
        c = d.contact[j]
        g = c.geom1 if c.geom1 in sup else (c.geom2 if c.geom2 in sup else -1)
        if g >= 0:
            mujoco.mj_contactForce(m, d, j, f6)
            force[sup[g]] += f6[0]
    p = world.cars[0]
    wheelbase = p.l_f + p.l_r
    static = np.array([p.l_r, p.l_f]) * p.m * 9.81 / wheelbase
    return np.array([force[0] + force[1], force[2] + force[3]]) / static


def _drive(path: str, road_contact: str, steps: int) -> tuple[np.ndarray, dict]:
    setup = RaceSetup(track=path, car="h2h", agents=("lqr",), laps=1, seed=0,
                      env_overrides={"road_contact": road_contact})  # fmt: skip
    core, agents = prepare_race(setup)
    actions = np.zeros((1, 2))
    loads = []
    for _ in range(steps):
        agent_actions(core, agents, actions)
        core.step(actions)
        loads.append(_axle_loads(core.world))
    summary = core.race.records[0].summary()
    core.close()
    return np.array(loads), summary


def test_supports_keep_their_contact_over_hills_and_banking(hilly) -> None:
    """lqr drives 12 s of the hilly track (most of a lap, up to 17 m/s): on the tangent planes
    every axle carries load at every control step, never more than 2.5 x its static load; on
    the road's convex pieces the same car loses an axle's contact in 2 % of the steps or more
    and takes peaks of 5 x (measured: 4 %, 10.7 x)."""
    _, path = hilly
    planes, summary = _drive(path, "planes", 600)
    assert summary["wall_collisions"] == 0
    assert planes.min() > 0.2 and planes.max() < 2.5, (planes.min(), planes.max())
    mesh, _ = _drive(path, "mesh", 600)
    # why the planes: the pieces' joints throw the car up
    assert (mesh == 0).mean() > 0.02 and mesh.max() > 5.0, ((mesh == 0).mean(), mesh.max())


def test_planes_follow_the_surface_and_the_car_spawns_on_it(hilly) -> None:
    tr, _ = hilly
    w = World(tr, ["h2h"])
    try:
        assert w.options.road_contact == "auto" and w._road is not None
        # no collision pieces: nothing would touch them (the visual road is still drawn)
        assert mujoco.mj_name2id(w.model, mujoco.mjtObj.mjOBJ_GEOM, "road_0") == -1
        assert mujoco.mj_name2id(w.model, mujoco.mjtObj.mjOBJ_GEOM, "road_visual") >= 0
        s0 = 61.0  # in a banked, climbing part of the track
        assert abs(float(tr.banking(s0))) > 0.03 and abs(float(np.gradient(tr.elevation(np.array([s0 - 1, s0 + 1])))[0])) > 0
        x, y = tr.xy(s0)
        w.reset(poses=[[x, y, float(tr.heading(s0)), 0.0]])
        point, normal = tr.surface_frames(np.array([s0]), np.array([0.0]))
        up = w.data.xmat[w.car_body_ids[0]].reshape(3, 3)[:, 2]
        assert np.dot(up, normal[0]) > 1 - 1e-9  # standing tilted with the road, not level
        for _ in range(50):  # 1 s standing: no settling drop, all four supports loaded
            w.step([[0.0, 0.0]])
        loads = _axle_loads(w)
        assert np.all(np.abs(loads - np.cos(float(tr.banking(s0)))) < 0.15), loads
        # coasting (frictionless supports, no brake) it rolls, but stays on the surface
        pos = w.data.xpos[w.car_body_ids[0]]
        s1, e1 = tr.to_frenet(pos[None, :2], s_hint=np.array([s0]))
        on, n1 = tr.surface_frames(np.ravel(s1), np.ravel(e1))
        assert abs(float(np.dot(pos - on[0], n1[0])) - w.cars[0].cg_height) < 0.01
        # every plane passes through the road surface under its support, with its normal
        d = w.data
        for k, (s, e) in enumerate(w._road.frenet):
            on, n = tr.surface_frames(np.array([s]), np.array([e]))
            mid = w._road.mocap_ids[k]
            assert np.allclose(d.mocap_pos[mid], on[0])
            zaxis = np.zeros(9)
            mujoco.mju_quat2Mat(zaxis, d.mocap_quat[mid])
            assert np.allclose(zaxis.reshape(3, 3)[:, 2], n[0], atol=1e-9)
    finally:
        w.close()


def test_flat_tracks_keep_the_one_road_plane() -> None:
    from mjrace.tracks.registry import load_track

    for mode in ("auto", "planes", "mesh"):
        w = World(load_track("test-0"), ["h2h"], options=WorldOptions(road_contact=mode))
        assert w._road is None and w.model.nmocap == 0 and w.model.geom("road").type == mujoco.mjtGeom.mjGEOM_PLANE
        w.close()
    with pytest.raises(ConfigError, match="road_contact"):
        WorldOptions(road_contact="trampoline")


def test_quaternions() -> None:
    rng = np.random.default_rng(0)
    n = rng.normal(size=(50, 3))
    n[:, 2] = np.abs(n[:, 2]) + 0.1
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    mat = np.zeros(9)
    for q, v in zip(quat_z_to(n), n):
        mujoco.mju_quat2Mat(mat, q)
        assert np.allclose(mat.reshape(3, 3)[:, 2], v)
    q = tilt_quat((0.0, 0.0, 1.0), 0.7)  # level: the yaw rotation alone
    assert np.allclose(q, [math.cos(0.35), 0.0, 0.0, math.sin(0.35)])
    mujoco.mju_quat2Mat(mat, np.array(tilt_quat(tuple(n[0]), 0.7)))
    assert np.allclose(mat.reshape(3, 3)[:, 2], n[0])


def test_surface_frames_are_the_mjcf_surface_and_its_normal(hilly) -> None:
    from mjrace.tracks.mjcf_geometry import surface_points

    tr, _ = hilly
    rng = np.random.default_rng(1)
    s, e = rng.uniform(0.0, tr.length, 300), rng.uniform(-3.0, 3.0, 300)
    points, normals = tr.surface_frames(s, e)
    assert np.allclose(points, surface_points(tr, s, e), atol=1e-12)
    h = 1e-4  # the normal is that of the surface the road pieces are cut from
    along = surface_points(tr, s + h, e) - surface_points(tr, s - h, e)
    across = surface_points(tr, s, e + h) - surface_points(tr, s, e - h)
    fd = np.cross(along, across)
    assert np.allclose(normals, fd / np.linalg.norm(fd, axis=1, keepdims=True), atol=1e-7)
    assert np.all(normals[:, 2] > 0.9)
    one = np.array([tr.surface_frame(a, b) for a, b in zip(s, e)])  # the scalar path
    assert np.allclose(one[:, :3], points, atol=1e-12) and np.allclose(one[:, 3:], normals, atol=1e-12)
