"""MJCF of a track: standalone export, clean simulation, walls that stop a fast box."""

from __future__ import annotations

import os
import re

import mujoco
import numpy as np
import pytest

from mjrace.collision import (
    CHASSIS_CONAFFINITY,
    CHASSIS_CONTYPE,
    GROUND_CONAFFINITY,
    GROUND_CONTYPE,
    GROUP_ROAD,
    GROUP_WALL_COLLISION,
    GROUP_WALL_RAY,
    SUPPORT_CONAFFINITY,
    SUPPORT_CONTYPE,
    WALL_CONAFFINITY,
    WALL_CONTYPE,
)
from mjrace.tracks.generator import GeneratorConfig, generate_track
from mjrace.tracks.mjcf import (
    TrackMjcfConfig,
    add_track_to_spec,
    build_track_spec,
    export_track_mjcf,
)
from mjrace.tracks.registry import get_track

BOX_HALF = (0.25, 0.15, 0.1)


def _add_box(spec, track, s, e, v_world, z=0.2, gravity=False):
    body = spec.worldbody.add_body(name="box")
    p = track.to_cartesian(np.array(s), np.array(e))
    body.pos = [float(p[0]), float(p[1]), z]
    body.add_freejoint(name="box_free")
    body.add_geom(name="box_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(BOX_HALF),
                  contype=CHASSIS_CONTYPE, conaffinity=CHASSIS_CONAFFINITY, mass=2.0)
    if not gravity:
        spec.option.gravity = [0.0, 0.0, 0.0]
    return np.asarray(v_world, dtype=float)


def _push(track, s, direction_sign, angle=0.0, speed=10.0, seconds=1.0):
    """Shoot a box from the centerline towards a wall; return its lateral offsets e(t)."""
    spec = build_track_spec(track)
    n = track.normal(s)
    t = track.tangent(s)
    v = speed * (np.cos(angle) * direction_sign * n + np.sin(angle) * t)
    _add_box(spec, track, s, 0.0, v)
    model = spec.compile()
    data = mujoco.MjData(model)
    data.qvel[:2] = v
    es = []
    s_cur = s
    for _ in range(int(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
        s_cur, e = track.to_frenet(data.qpos[:2].copy(), s_hint=s_cur)
        es.append(float(e))
    assert all(w.number == 0 for w in data.warning)
    return np.asarray(es)


@pytest.fixture(scope="module")
def track():
    return get_track("paper16-ccw-steep-0")


def test_export_loads_standalone_and_simulates_without_warnings(track, tmp_path):
    xml = export_track_mjcf(track, tmp_path / "out")
    files = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert "track.xml" in files and sum(f.endswith(".stl") for f in files) >= 4
    cwd = os.getcwd()
    try:
        os.chdir(tmp_path)  # from another directory: mesh paths are relative to the XML
        model = mujoco.MjModel.from_xml_path(str(xml))
    finally:
        os.chdir(cwd)
    names = {model.geom(i).name for i in range(model.ngeom)}
    assert {"road", "wall_left_0", "wall_right_0", "wall_left_visual_0", "wall_right_visual_0",
            "start_line", "road_visual"} <= names
    # Add a falling ball with a support contact and simulate 2 s.
    spec = mujoco.MjSpec.from_file(str(xml))
    b = spec.worldbody.add_body(name="ball", pos=[*track.xy(5.0).tolist(), 0.5])
    b.add_freejoint()
    b.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1], contype=SUPPORT_CONTYPE,
               conaffinity=SUPPORT_CONAFFINITY, condim=1, mass=1.0)
    m = spec.compile()
    d = mujoco.MjData(m)
    for _ in range(int(2.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    assert all(w.number == 0 for w in d.warning)
    assert abs(d.qpos[2] - 0.1) < 0.01  # rests on the road plane
    assert np.all(np.isfinite(d.qpos))


def test_geom_groups_and_masks(track):
    spec = mujoco.MjSpec()
    geoms = add_track_to_spec(spec, track)
    model = spec.compile()
    road = model.geom("road")
    assert (road.contype[0], road.conaffinity[0], road.group[0]) == (GROUND_CONTYPE, GROUND_CONAFFINITY, GROUP_ROAD)
    ids = geoms.wall_ids(model)
    assert len(ids) == geoms.n_walls > 50 and np.all(ids >= 0)
    assert np.all(model.geom_contype[ids] == WALL_CONTYPE)
    assert np.all(model.geom_conaffinity[ids] == WALL_CONAFFINITY)
    assert np.all(model.geom_group[ids] == GROUP_WALL_COLLISION)
    assert len(geoms.wall_left_visual) >= 2 and len(geoms.wall_right_visual) >= 2
    for name in geoms.wall_left_visual + geoms.wall_right_visual:
        g = model.geom(name)
        assert (g.contype[0], g.conaffinity[0], g.group[0]) == (0, 0, GROUP_WALL_RAY)
    for name in geoms.road_visual:
        assert model.geom(name).group[0] == GROUP_ROAD and model.geom(name).contype[0] == 0
    assert model.camera("overhead").id >= 0 and model.nlight == 2


def test_wall_inner_faces_sit_on_the_boundary(track):
    spec = mujoco.MjSpec()
    geoms = add_track_to_spec(spec, track)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for side, names in (("left", geoms.wall_left), ("right", geoms.wall_right)):
        ids = geoms.ids(model, names)
        pos = data.geom_xpos[ids, :2]
        mats = data.geom_xmat[ids].reshape(-1, 3, 3)
        half_t = model.geom_size[ids, 1]
        sign = 1.0 if side == "left" else -1.0
        inner = pos - sign * half_t[:, None] * mats[:, :2, 1]  # box y axis points outward on the left
        s, e = track.to_frenet(inner)
        w = track.width_left(s) if side == "left" else track.width_right(s)
        err = np.abs(sign * e - w)
        assert err.max() < 0.03, (side, err.max())
    # consecutive boxes overlap: no gap along the boundary
    assert np.all(np.diff(geoms.wall_left_s, axis=0) >= 0)


def test_straight_and_curve_walls_stop_a_10_mps_box(track):
    s = track.sample(0.5)
    kappa = track.curvature(s)
    s_straight = float(s[np.argmin(np.abs(kappa))])
    s_curve = float(s[np.argmax(np.abs(kappa))])
    outside = -1.0 if kappa[np.argmax(np.abs(kappa))] > 0 else 1.0
    for s0, sign, angle in ((s_straight, 1.0, 0.0), (s_straight, -1.0, 0.0),
                            (s_curve, outside, 0.0), (s_curve, outside, 0.8),
                            (s_curve, -outside, 0.6)):
        es = _push(track, s0, sign, angle)
        w = float(track.width_left(s0) if sign > 0 else track.width_right(s0))
        reach = np.max(sign * es)
        # the box (half-diagonal < 0.3 m) never gets its centre past the boundary
        assert reach < w, (s0, sign, angle, reach, w)
        assert reach > w - 0.6  # it did reach the wall
        assert abs(es[-1]) < w + 0.1


def test_elevated_banked_track_uses_slabs_and_holds_a_ball():
    cfg = GeneratorConfig(elevation_amplitude_m=1.0, bank_max_rad=0.1)
    tr = generate_track(5, "cw", "moderate", cfg)
    assert tr.has_elevation and tr.has_banking
    spec = build_track_spec(tr, TrackMjcfConfig(checkpoint_spacing_m=0))
    s0 = 20.0
    p = tr.xy(s0)
    z0 = float(tr.elevation(s0))
    b = spec.worldbody.add_body(name="ball", pos=[float(p[0]), float(p[1]), z0 + 0.3])
    b.add_freejoint()
    b.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1], contype=SUPPORT_CONTYPE,
               conaffinity=SUPPORT_CONAFFINITY, condim=1, mass=1.0)
    m = spec.compile()
    assert m.geom("road_0").type == mujoco.mjtGeom.mjGEOM_MESH
    d = mujoco.MjData(m)
    for _ in range(int(0.5 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    assert all(w.number == 0 for w in d.warning)
    s1, e1 = tr.to_frenet(d.qpos[:2].copy(), s_hint=s0)
    z_road = float(tr.elevation(s1) + e1 * np.tan(tr.banking(s1)))
    assert abs(d.qpos[2] - 0.1 - z_road) < 0.05


def _road_heights(m, d, track, e_frac, s):
    """Heights of the collision road under the points at ``e_frac`` of the half width (rays
    down that see only the ``road_<i>`` pieces: the visual ribbon lies above them)."""
    from mjrace.tracks.mjcf_geometry import surface_points

    groups = m.geom_group.copy()
    for i in range(m.ngeom):  # the pieces in group 0, everything else out of the rays' mask
        m.geom_group[i] = 0 if re.fullmatch(r"road_\d+", m.geom(i).name) else 5
    mask = np.array([1, 0, 0, 0, 0, 0], dtype=np.uint8)
    gid = np.zeros(1, dtype=np.int32)
    out = []
    for si in s:
        w = float(track.width_left(si) if e_frac > 0 else track.width_right(si))
        p = surface_points(track, np.array(si), e_frac * w)
        dist = mujoco.mj_ray(m, d, p + [0.0, 0.0, 2.0], np.array([0.0, 0.0, -1.0]), mask, 1, -1, gid)
        assert dist > 0, (si, e_frac)
        out.append((p[2] + 2.0 - dist, p[2]))
    m.geom_group[:] = groups
    return np.array(out)


def test_banked_road_has_no_steps_at_the_joints_of_its_pieces():
    """Across the whole width, the collision surface of a banked, elevated track follows the
    road (within a few cm) and rises by no more per 5 cm than its slope gives: no step at the
    joints for a support to catch on (the tilted boxes of before had 2.5 cm at the edges)."""
    tr = generate_track(31, "cw", "moderate", GeneratorConfig(elevation_amplitude_m=2.0,
                                                               bank_max_rad=np.radians(6.0)))
    m = build_track_spec(tr, TrackMjcfConfig(checkpoint_spacing_m=0)).compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    s = np.arange(0.0, tr.length, 0.05)
    for e_frac in (-0.95, -0.5, 0.0, 0.5, 0.95):
        h = _road_heights(m, d, tr, e_frac, s)
        assert np.max(np.abs(h[:, 0] - h[:, 1])) < 0.04, e_frac
        # the largest change per 5 cm is the road's own slope (12 % at most: 6 mm), no step
        assert np.max(np.abs(np.diff(h[:, 0]))) < 0.008, e_frac


def test_twisted_road_pieces_are_split_into_strips_without_kinks():
    """A piece whose four top corners are not coplanar (climbing through a bend, changing
    banking) is split across the road until the kink of its surface along the road is at most
    ``slab_max_kink_rad``: rays every centimetre see no slope change above it away from the
    joints; one piece per cross-section kinks by several times that along its diagonal."""
    tr = generate_track(31, "cw", "moderate", GeneratorConfig(elevation_amplitude_m=2.0,
                                                               bank_max_rad=np.radians(6.0)))
    s = np.arange(30.0, 60.0, 0.01)
    n = max(8, int(np.ceil(tr.length / TrackMjcfConfig().slab_length_m)))
    joints = np.linspace(0.0, tr.length, n + 1)
    away = np.min(np.abs(s[1:-1, None] - joints[None, :]), axis=1) > 0.03
    kinks = {}
    for tol in (0.001, 1.0):
        cfg = TrackMjcfConfig(checkpoint_spacing_m=0, slab_max_kink_rad=tol)
        m = build_track_spec(tr, cfg).compile()
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        h = _road_heights(m, d, tr, 0.5, s)[:, 0]
        kinks[tol] = np.abs(np.diff(h, 2) / 0.01)[away]
        pieces = sum(1 for i in range(m.ngeom) if re.fullmatch(r"road_\d+", m.geom(i).name))
        assert (pieces > n) == (tol < 1.0)
    assert np.max(kinks[0.001]) < 0.0015, np.max(kinks[0.001])
    assert np.max(kinks[1.0]) > 0.003


@pytest.mark.parametrize("piece_m", [0.0, 7.0, 20.0])
def test_wall_ray_mesh_pieces_close_the_loop(track, piece_m):
    """Rays from the centerline along the normal hit the ray meshes at the boundary everywhere,
    joins between pieces included (no gaps), whatever the piece length."""
    from mjrace.tracks.mjcf import TrackMjcfConfig

    spec = mujoco.MjSpec()
    geoms = add_track_to_spec(spec, track, TrackMjcfConfig(wall_ray_mesh_length_m=piece_m))
    expected = 1 if piece_m == 0 else max(1, round(track.length / piece_m))
    assert len(geoms.wall_left_visual) == len(geoms.wall_right_visual) == expected
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    group = np.zeros(6, dtype=np.uint8)
    group[GROUP_WALL_RAY] = 1
    gid = np.zeros(1, dtype=np.int32)
    # every piece join lies within a breakpoint spacing of j * length / pieces; sample densely
    # around those and evenly elsewhere (off the exact breakpoints: a ray exactly along a shared
    # triangle edge is a measure-zero case that MuJoCo's ray-triangle test may miss)
    joins = np.arange(max(expected, 1)) * track.length / max(expected, 1)
    near = (joins[:, None] + np.linspace(-2.0, 2.0, 41)[None, :] + 0.0037).ravel()
    s = np.concatenate([np.linspace(0.0, track.length, 400, endpoint=False) + 0.0137, near]) % track.length
    p = track.xy(s)
    nrm = track.normal(s)
    for k in range(len(s)):
        for sign, width in ((1.0, track.width_left(s[k])), (-1.0, track.width_right(s[k]))):
            d = mujoco.mj_ray(model, data, [p[k, 0], p[k, 1], 0.1], [*(sign * nrm[k]), 0.0],
                              group, 1, -1, gid)
            assert abs(d - width) < 0.05, (s[k], sign, d, width)


def test_lqr_laps_a_generated_3d_track_and_the_trace_shows_the_climb(tmp_path):
    """``mjrace track generate --elevation 2 --banking 6``, then ``mjrace race --trace``:
    ``lqr`` laps it without a wall contact and its trace spans the profile's height (with the
    tilted boxes of before it went off the track on every one of six such tracks)."""
    import csv
    import json

    from mjrace.cli import main

    track_csv, trace_csv, out = tmp_path / "t3d.csv", tmp_path / "trace.csv", tmp_path / "race.json"
    assert main(["track", "generate", "--seed", "202", "--elevation", "2", "--banking", "6",
                 "--out", str(track_csv)]) == 0
    assert main(["race", "--track", str(track_csv), "--agents", "lqr", "--laps", "1", "--no-progress",
                 "--trace", str(trace_csv), "--json", str(out)]) == 0
    car = json.loads(out.read_text())["cars"][0]
    assert car["end_reason"] == "race_finished" and car["wall_collisions"] == 0
    z = [float(r["z"]) for r in csv.DictReader(trace_csv.open())]
    assert max(z) - min(z) > 3.0
