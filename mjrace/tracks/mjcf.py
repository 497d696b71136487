"""Build a track into a MuJoCo model (``mujoco.MjSpec``): road, walls, visual meshes, markers.

Layout (see :mod:`mjrace.collision` for the bitmasks):

* **Road.** A flat track gets one large plane ``"road"`` (contype/conaffinity
  ``GROUND_*``: it only holds up the cars' frictionless support spheres). A track with elevation
  or banking gets convex pieces ``"road_{i}"`` instead (each the hull of the road between two
  cross-sections, sharing them with its neighbours: no steps), because a mesh collides as its
  convex hull and a ring-shaped road mesh would be wrong.
* **Walls.** Per side, a chain of collision boxes ``"wall_left_{i}"`` / ``"wall_right_{i}"``
  (group ``GROUP_WALL_COLLISION``, ``WALL_*`` masks: they only collide with chassis). Each box
  spans a chord of the boundary; the chords are chosen adaptively so that no chord departs from
  the boundary by more than ``wall_sagitta_tol_m`` and none is longer than
  ``wall_segment_length_m`` (both scale with the track width, so a 12 m wide real circuit gets
  proportionally longer pieces). The inner face of each box is placed at the *mean* offset of
  the boundary over its chord, so it sits on the boundary to within a third of the tolerance,
  and each box is extended by ``wall_overlap_m`` past its ends so no gap opens at the vertices.
* **Visual meshes** (trimesh, ``contype = conaffinity = 0``): ``"road_visual"`` (asphalt ribbon),
  ``"kerb_red"`` / ``"kerb_white"`` (alternating stripes, group ``GROUP_ROAD``) and
  ``"wall_left_visual_{k}"`` / ``"wall_right_visual_{k}"`` (group ``GROUP_WALL_RAY``): each
  side's wall as a few meshes about ``wall_ray_mesh_length_m`` long, which lidar rays hit cheaply
  instead of hundreds of boxes (``mj_multiRay`` skips the pieces beyond the lidar range).
* **Markers**: a chequered start/finish band at ``s = 0`` (``"start_line"``, a white box,
  with dark squares ``"start_square_{k}"``) and ``"checkpoint_{k}"`` every
  ``checkpoint_spacing_m`` (visual only: ``contype = conaffinity = 0``, group ``GROUP_ROAD``,
  which lidar rays ignore), two lights and an ``"overhead"`` camera.
* **Sky**: a gradient skybox texture ``"mjrace_sky"`` and a matching horizon haze.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from mjrace.collision import (
    GROUND_CONAFFINITY,
    GROUND_CONTYPE,
    GROUP_ROAD,
    GROUP_WALL_COLLISION,
    GROUP_WALL_RAY,
    WALL_CONAFFINITY,
    WALL_CONTYPE,
)
from mjrace.errors import TrackError
from mjrace.mjutil import compile_spec  # a World's callback must be off to compile
from mjrace.tracks.crossings import find_crossings
from mjrace.tracks.mjcf_config import RGBA, TrackGeoms, TrackMjcfConfig
from mjrace.tracks.mjcf_geometry import (
    MeshSink,
    mesh_pieces,
    ribbon_mesh,
    surface_points,
    visual_samples,
    wall_mesh_pieces,
    wall_segments,
    yaw_quat,
)
from mjrace.tracks.track import Track

__all__ = [
    "TrackGeoms", "TrackMjcfConfig", "add_skybox", "add_track_to_spec", "build_track_spec", "export_track_mjcf",
    "wall_segments",
]


# ---------------------------------------------------------------------- spec assembly
def add_skybox(spec: mujoco.MjSpec, config: TrackMjcfConfig | None = None) -> str:
    """Add the gradient skybox texture ``"mjrace_sky"`` and the horizon haze to ``spec``."""
    cfg = config or TrackMjcfConfig()
    spec.add_texture(name="mjrace_sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, width=256, height=256,
                     rgb1=list(cfg.sky_top_rgb), rgb2=list(cfg.sky_horizon_rgb))
    spec.visual.rgba.haze = list(cfg.haze_rgba)
    return "mjrace_sky"


def _material(spec: mujoco.MjSpec, name: str, rgba: RGBA, texture: str | None = None,
              texrepeat: tuple[float, float] = (1.0, 1.0)) -> str:
    mat = spec.add_material(name=name, rgba=list(rgba))
    if texture is not None:
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = texture
        mat.texrepeat = list(texrepeat)
        mat.texuniform = True
    return name


def _add_walls(spec, track, side, cfg, geoms: TrackGeoms) -> np.ndarray:
    s_b, b_b, (s_dense, b_dense, idx) = wall_segments(track, side, cfg)
    sign = 1.0 if side == "left" else -1.0
    t = cfg.wall_thickness_m
    names = []
    spans = []
    flat = track.is_flat
    for k in range(len(idx) - 1):
        i, j = idx[k], idx[k + 1]
        a, b = b_dense[i], b_dense[j]
        d = b - a
        length = float(np.linalg.norm(d))
        u = d / length
        o = sign * np.array([-u[1], u[0]])  # outward normal of the chord
        dev = (b_dense[i:j + 1] - a) @ o
        shift = float(np.mean(dev))
        centre_xy = 0.5 * (a + b) + (shift + 0.5 * t) * o
        if flat:
            z_lo, z_hi = -cfg.wall_depth_m, cfg.wall_height_m
        else:
            ss = s_dense[i:j + 1]
            w = track.width_left(ss) if side == "left" else track.width_right(ss)
            z = surface_points(track, ss, sign * w)[:, 2]
            z_lo, z_hi = float(z.min()) - cfg.wall_depth_m, float(z.max()) + cfg.wall_height_m
        name = f"wall_{side}_{k}"
        spec.worldbody.add_geom(
            name=name, type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[float(centre_xy[0]), float(centre_xy[1]), 0.5 * (z_lo + z_hi)],
            quat=yaw_quat(float(np.arctan2(u[1], u[0]))),
            size=[0.5 * length + cfg.wall_overlap_m, 0.5 * t, 0.5 * (z_hi - z_lo)],
            contype=WALL_CONTYPE, conaffinity=WALL_CONAFFINITY, group=GROUP_WALL_COLLISION,
            rgba=list(cfg.wall_rgba), condim=3,
        )
        names.append(name)
        spans.append((s_dense[i], s_dense[j]))
    if side == "left":
        geoms.wall_left = names
        geoms.wall_left_s = np.asarray(spans)
    else:
        geoms.wall_right = names
        geoms.wall_right_s = np.asarray(spans)
    return s_b


#: The 12 triangles of a slab piece: top quad (0-3: right/left at the start, right/left at the
#: end), bottom quad (4-7, the same below), and the four sides.
_SLAB_FACES = np.array([
    [0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6],
    [0, 1, 4], [1, 5, 4], [2, 6, 3], [3, 6, 7],
    [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5],
])


def _add_slabs(spec, track, cfg, geoms: TrackGeoms, sink: MeshSink) -> None:
    """Convex road pieces, one per ``slab_length_m`` of centerline: the hull of the road surface
    between two cross-sections (each a straight segment across the banked road, ``slab_margin_m``
    beyond each boundary) and the same ``slab_thickness_m`` below. Neighbours share their
    cross-section exactly, so the surface has no step or gap at the joints (tilted boxes that
    overlapped did: up to 2.5 cm at the road's edge where the banking changes, which a car at
    speed catches on)."""
    n = max(8, int(np.ceil(track.length / cfg.slab_length_m)))
    edges = np.linspace(0.0, track.length, n + 1)
    margin = cfg.slab_margin_m
    section = []
    for sk in edges:
        sk_arr = np.array(sk)
        right = surface_points(track, sk_arr, -float(track.width_right(sk)) - margin)
        left = surface_points(track, sk_arr, float(track.width_left(sk)) + margin)
        section.append((right, left))
    count = 0
    for k in range(n):
        (r_a, l_a), (r_b, l_b) = section[k], section[k + 1]
        strips = _strip_count(r_a, l_a, r_b, l_b, cfg)
        for j in range(strips):
            f0, f1 = j / strips, (j + 1) / strips
            top = np.array([r_a + f0 * (l_a - r_a), r_a + f1 * (l_a - r_a),
                            r_b + f0 * (l_b - r_b), r_b + f1 * (l_b - r_b)])  # fmt: skip
            tx = 0.5 * ((top[2] + top[3]) - (top[0] + top[1]))
            ly = 0.5 * ((top[1] + top[3]) - (top[0] + top[2]))
            up = np.cross(tx, ly)
            up /= np.linalg.norm(up)
            v = np.concatenate([top, top - cfg.slab_thickness_m * up])
            name = f"road_{count}"
            count += 1
            sink.add(spec, name, v, _SLAB_FACES)
            spec.worldbody.add_geom(
                name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name,
                contype=GROUND_CONTYPE, conaffinity=GROUND_CONAFFINITY, group=GROUP_ROAD,
                material="mjrace_road", condim=1,
            )
            geoms.road.append(name)


def _strip_count(r_a, l_a, r_b, l_b, cfg) -> int:
    """Strips across the road for the piece between two cross-sections, so that the kink along
    the road inside each strip stays within ``cfg.slab_max_kink_rad``.

    The four corners of a piece are not coplanar wherever the road curves in plan while it
    climbs, or where its banking changes (the cross-sections are straight but not parallel in
    3-D), and a convex hull's top over four such corners is a roof of two triangles with a kink
    along their diagonal of about twist / length, whatever the length: on a generated track with
    2 m of elevation 0.005 rad in every piece, which throws a car without suspension off its
    supports at speed. A strip 1/k of the width has 1/k of the twist."""
    n = np.cross(l_a - r_a, r_b - r_a)
    n /= np.linalg.norm(n)
    twist = abs(float(np.dot(n, l_b - r_a)))
    length = 0.5 * float(np.linalg.norm((r_b + l_b) - (r_a + l_a)))
    k = int(np.ceil(twist / (cfg.slab_max_kink_rad * max(length, 1e-9)) - 1e-9))
    return min(max(1, k), cfg.slab_max_strips)


def _bridge_span(track: Track, s_up: float, z_low: float, step: float) -> np.ndarray:
    """Arc lengths (unwrapped, increasing) of the upper branch around ``s_up`` while its road
    is more than a metre above the lower road's height ``z_low``: the bridge and its ramps'
    raised parts."""
    lo = hi = s_up
    limit = 0.5 * track.length
    while hi - s_up < limit and float(track.elevation(hi + step)) - z_low > 1.0:
        hi += step
    while s_up - lo < limit and float(track.elevation(lo - step)) - z_low > 1.0:
        lo -= step
    return np.arange(lo, hi + 0.5 * step, step)


def _add_bridges(spec, track: Track, cfg: TrackMjcfConfig, geoms: TrackGeoms, sink: MeshSink,
                 ground_z: float) -> None:  # fmt: skip
    """A deck under the raised road of each bridge and pillars beside the road below it,
    from the ground plane up (visual only: the road above holds the cars, the walls keep them
    off the pillars)."""
    for k, c in enumerate(find_crossings(track)):
        if abs(c.separation_m) < 1.0:
            continue
        s_up, s_low, win_low = (c.s_b, c.s_a, c.window_a) if c.separation_m > 0 else (c.s_a, c.s_b, c.window_b)
        z_low = float(track.elevation(s_low))
        span = _bridge_span(track, s_up, z_low, cfg.slab_length_m)
        if len(span) < 2:
            continue
        wt = cfg.wall_thickness_m
        for i in range(len(span) - 1):
            corners = []
            for sk in (span[i], span[i + 1]):
                sk_arr = np.array(track.wrap(sk))
                for e in (-float(track.width_right(sk_arr)) - wt, float(track.width_left(sk_arr)) + wt):
                    corners.append(surface_points(track, sk_arr, e) - [0.0, 0.0, 0.01])
            top = np.array([corners[0], corners[1], corners[2], corners[3]])
            v = np.concatenate([top, top - [0.0, 0.0, cfg.deck_thickness_m]])
            name = f"bridge_{k}_deck_{i}"
            sink.add(spec, name, v, _SLAB_FACES)
            spec.worldbody.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name,
                                    contype=0, conaffinity=0, group=GROUP_ROAD,
                                    material="mjrace_wall")  # fmt: skip
            geoms.bridges.append(name)
        # the road below, near the crossing: pillars keep clear of it
        s_below = np.linspace(win_low[0], win_low[1] + (track.length if win_low[1] < win_low[0] else 0.0), 60)
        below = track.xy(track.wrap(s_below))
        w_below = np.maximum(track.width_left(track.wrap(s_below)), track.width_right(track.wrap(s_below)))
        half = 0.5 * cfg.pillar_width_m
        n_pillars = 0
        for sk in np.arange(span[0], span[-1], cfg.pillar_spacing_m) + 0.5 * cfg.pillar_spacing_m:
            sk_arr = np.array(track.wrap(sk))
            for e in (-float(track.width_right(sk_arr)) - wt - half, float(track.width_left(sk_arr)) + wt + half):
                p = surface_points(track, sk_arr, e)
                gap = np.hypot(*(below - p[:2]).T) - w_below - wt
                if np.min(gap) < cfg.pillar_clearance_m + half:
                    continue
                top_z = float(p[2]) - cfg.deck_thickness_m
                if top_z - ground_z < 0.5:
                    continue
                name = f"bridge_{k}_pillar_{n_pillars}"
                n_pillars += 1
                spec.worldbody.add_geom(
                    name=name, type=mujoco.mjtGeom.mjGEOM_BOX,
                    size=[half, half, 0.5 * (top_z - ground_z)],
                    pos=[float(p[0]), float(p[1]), 0.5 * (top_z + ground_z)],
                    quat=yaw_quat(float(track.heading(sk_arr))), contype=0, conaffinity=0,
                    group=GROUP_ROAD, material="mjrace_wall",
                )  # fmt: skip
                geoms.bridges.append(name)


def add_track_to_spec(
    spec: mujoco.MjSpec, track: Track, config: TrackMjcfConfig | None = None,
    mesh_files: dict[str, bytes] | None = None,
) -> TrackGeoms:
    """Add ``track`` (road, walls, visual meshes, markers, lights, camera) to ``spec``.

    Args:
        spec: an existing spec; geoms go into its worldbody.
        track: the track.
        config: sizes and colours.
        mesh_files: if given, meshes are referenced as STL files whose bytes are put in this
            dict (and in ``spec.assets``) instead of inline vertices — used for export.

    Returns:
        the names of what was added.
    """
    cfg = config or TrackMjcfConfig()
    geoms = TrackGeoms()
    sink = MeshSink(mesh_files)
    wb = spec.worldbody
    # ---- materials and textures
    add_skybox(spec, cfg)
    spec.add_texture(name="mjrace_grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=256, height=256,
                     rgb1=list(cfg.ground_rgba[:3]),
                     rgb2=[0.9 * c for c in cfg.ground_rgba[:3]])
    _material(spec, "mjrace_ground", cfg.ground_rgba, "mjrace_grid", (0.2, 0.2))
    _material(spec, "mjrace_road", cfg.road_rgba)
    _material(spec, "mjrace_kerb_red", cfg.kerb_red_rgba)
    _material(spec, "mjrace_kerb_white", cfg.kerb_white_rgba)
    _material(spec, "mjrace_wall", cfg.wall_rgba)
    # ---- road
    s_all = track.sample(1.0)
    edges = np.concatenate([
        track.to_cartesian(s_all, track.width_left(s_all) + cfg.wall_thickness_m),
        track.to_cartesian(s_all, -track.width_right(s_all) - cfg.wall_thickness_m)])
    lo, hi = edges.min(axis=0), edges.max(axis=0)
    centre = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo) + cfg.road_plane_margin_m
    z_min = float(np.min(track.elevation(s_all))) if track.has_elevation else 0.0
    if track.is_flat:
        wb.add_geom(name="road", type=mujoco.mjtGeom.mjGEOM_PLANE,
                    pos=[float(centre[0]), float(centre[1]), 0.0],
                    size=[float(half[0]), float(half[1]), 1.0],
                    contype=GROUND_CONTYPE, conaffinity=GROUND_CONAFFINITY, group=GROUP_ROAD,
                    material="mjrace_ground", condim=1)
        geoms.road.append("road")
    else:
        if cfg.road_pieces:
            _add_slabs(spec, track, cfg, geoms, sink)
        drop = 2.0 * cfg.wall_height_m + float(np.max(np.abs(np.tan(track.banking(s_all))))) * \
            float(np.max(track.width_left(s_all) + track.width_right(s_all)))
        wb.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE,
                    pos=[float(centre[0]), float(centre[1]), z_min - drop],
                    size=[float(half[0]), float(half[1]), 1.0], contype=0, conaffinity=0,
                    group=GROUP_ROAD, material="mjrace_ground")
        geoms.road_visual.append("ground")
        _add_bridges(spec, track, cfg, geoms, sink, z_min - drop)
    # ---- visual road and kerbs
    sv = visual_samples(track, cfg)
    lift = np.array([0.0, 0.0, cfg.visual_lift_m])
    wl, wr = track.width_left(sv), track.width_right(sv)
    v, f = ribbon_mesh(surface_points(track, sv, wl) + lift, surface_points(track, sv, -wr) + lift)
    sink.add(spec, "road_visual", v, f)
    wb.add_geom(name="road_visual", type=mujoco.mjtGeom.mjGEOM_MESH, meshname="road_visual",
                contype=0, conaffinity=0, group=GROUP_ROAD, material="mjrace_road")
    geoms.road_visual.append("road_visual")
    stripe = (np.floor(sv / cfg.kerb_stripe_length_m).astype(int) % 2) == 0
    kw = cfg.kerb_width_m
    for colour, mask in (("red", stripe), ("white", ~stripe)):
        parts = [
            mesh_pieces(surface_points(track, sv, wl) + 2 * lift, surface_points(track, sv, wl - kw) + 2 * lift,
                    mask),
            mesh_pieces(surface_points(track, sv, -wr + kw) + 2 * lift, surface_points(track, sv, -wr) + 2 * lift,
                    mask),
        ]
        v = np.concatenate([parts[0][0], parts[1][0]])
        f = np.concatenate([parts[0][1], parts[1][1] + len(parts[0][0])])
        if len(f) == 0:
            continue
        name = f"kerb_{colour}"
        sink.add(spec, name, v, f)
        wb.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, contype=0,
                    conaffinity=0, group=GROUP_ROAD, material=f"mjrace_kerb_{colour}")
        geoms.road_visual.append(name)
    # ---- walls: collision boxes and a few ray/visual meshes per side
    for side in ("left", "right"):
        s_b = _add_walls(spec, track, side, cfg, geoms)
        names = geoms.wall_left_visual if side == "left" else geoms.wall_right_visual
        for k, (v, f) in enumerate(wall_mesh_pieces(track, s_b, side, cfg)):
            name = f"wall_{side}_visual_{k}"
            sink.add(spec, name, v, f)
            wb.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, contype=0,
                        conaffinity=0, group=GROUP_WALL_RAY, material="mjrace_wall")
            names.append(name)
    # ---- markers
    def line(name: str, s: float, rgba: RGBA) -> None:
        wl0, wr0 = float(track.width_left(s)), float(track.width_right(s))
        p = surface_points(track, np.array(s), 0.5 * (wl0 - wr0)) + 3 * lift
        wb.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=p.tolist(),
                    quat=yaw_quat(float(track.heading(s))),
                    size=[0.5 * cfg.line_width_m, 0.5 * (wl0 + wr0), 0.002],
                    contype=0, conaffinity=0, group=GROUP_ROAD, rgba=list(rgba))

    # start/finish: a white band with dark squares on it, across the road at s = 0
    wl0, wr0 = float(track.width_left(0.0)), float(track.width_right(0.0))
    n_across = max(2, int(round((wl0 + wr0) / cfg.start_square_m)))
    n_along = max(1, int(round(cfg.start_line_length_m / cfg.start_square_m)))
    side_e, side_s = (wl0 + wr0) / n_across, cfg.start_line_length_m / n_along
    yaw0 = float(track.heading(0.0))
    t0 = np.array([np.cos(yaw0), np.sin(yaw0), 0.0])
    p0 = surface_points(track, np.array(0.0), 0.5 * (wl0 - wr0)) + 3 * lift
    wb.add_geom(name="start_line", type=mujoco.mjtGeom.mjGEOM_BOX, pos=p0.tolist(),
                quat=yaw_quat(yaw0), size=[0.5 * cfg.start_line_length_m, 0.5 * (wl0 + wr0), 0.002],
                contype=0, conaffinity=0, group=GROUP_ROAD, rgba=list(cfg.line_rgba))
    for a in range(n_along):
        for b in range(n_across):
            if (a + b) % 2:
                continue
            e = wl0 - (b + 0.5) * side_e
            ds = -0.5 * cfg.start_line_length_m + (a + 0.5) * side_s
            p = surface_points(track, np.array(0.0), e) + ds * t0 + 4 * lift
            name = f"start_square_{len(geoms.start_squares)}"
            wb.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=p.tolist(),
                        quat=yaw_quat(yaw0), size=[0.5 * side_s, 0.5 * side_e, 0.002],
                        contype=0, conaffinity=0, group=GROUP_ROAD,
                        rgba=list(cfg.start_square_rgba))
            geoms.start_squares.append(name)
    if cfg.checkpoint_spacing_m > 0:
        n_cp = min(cfg.max_checkpoint_markers, int(track.length // cfg.checkpoint_spacing_m))
        for k in range(1, n_cp):
            name = f"checkpoint_{k}"
            line(name, k * track.length / n_cp, cfg.checkpoint_rgba)
            geoms.checkpoints.append(name)
    # ---- lights and camera
    extent = float(np.max(hi - lo)) * cfg.camera_margin
    z_top = float(np.max(track.elevation(s_all))) if track.has_elevation else 0.0
    h_light = z_top + max(cfg.light_height_m, 0.5 * extent)
    wb.add_light(name="sun", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                 pos=[float(centre[0]), float(centre[1]), h_light], dir=[0.3, 0.2, -1.0],
                 diffuse=[0.7, 0.7, 0.7], specular=[0.1, 0.1, 0.1],
                 castshadow=cfg.cast_shadows)
    wb.add_light(name="fill", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                 pos=[float(centre[0]), float(centre[1]), h_light], dir=[-0.3, -0.2, -1.0],
                 diffuse=[0.3, 0.3, 0.3], specular=[0.0, 0.0, 0.0], castshadow=False)
    geoms.lights = ["sun", "fill"]
    h_cam = z_top + 0.5 * extent / np.tan(np.radians(0.5 * cfg.camera_fovy_deg))
    wb.add_camera(name="overhead", pos=[float(centre[0]), float(centre[1]), float(h_cam)],
                  quat=[1.0, 0.0, 0.0, 0.0], fovy=cfg.camera_fovy_deg)
    if mesh_files is not None:
        spec.assets = dict(mesh_files)
    return geoms


def build_track_spec(track: Track, config: TrackMjcfConfig | None = None,
                     mesh_files: dict[str, bytes] | None = None) -> mujoco.MjSpec:
    """A new spec holding only ``track``, with option and visual settings for racing."""
    cfg = config or TrackMjcfConfig()
    spec = mujoco.MjSpec()
    spec.modelname = f"mjrace_track_{_safe(track.name)}"
    spec.option.timestep = cfg.timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.global_.offwidth, spec.visual.global_.offheight = cfg.offscreen_size
    spec.visual.headlight.ambient = [0.3, 0.3, 0.3]
    spec.visual.headlight.diffuse = [0.4, 0.4, 0.4]
    add_track_to_spec(spec, track, cfg, mesh_files)
    s = track.sample(1.0)
    xy = track.xy(s)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    spec.stat.center = [float(0.5 * (lo[0] + hi[0])), float(0.5 * (lo[1] + hi[1])), 0.0]
    spec.stat.extent = float(np.max(hi - lo))
    return spec


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def export_track_mjcf(track: Track, out_dir: str | Path,
                      config: TrackMjcfConfig | None = None) -> Path:
    """Write ``out_dir/track.xml`` and its STL meshes; the XML loads on its own with
    ``mujoco.MjModel.from_xml_path``. Returns the XML path."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise TrackError(f"cannot create output directory {out}: {exc}") from None
    files: dict[str, bytes] = {}
    spec = build_track_spec(track, config, mesh_files=files)

    compile_spec(spec)
    xml = spec.to_xml()
    for fname, data in files.items():
        (out / fname).write_bytes(data)
    path = out / "track.xml"
    path.write_text(xml)
    return path
