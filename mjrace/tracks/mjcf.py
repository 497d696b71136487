"""Build a track into a MuJoCo model (``mujoco.MjSpec``): road, walls, visual meshes, markers.

Layout (see :mod:`mjrace.collision` for the bitmasks):

* **Road.** A flat track gets one large plane ``"road"`` (contype/conaffinity
  ``GROUND_*``: it only holds up the cars' frictionless support spheres). A track with elevation
  or banking gets convex slabs ``"road_{i}"`` (boxes tilted to the local slope and bank) instead,
  because a mesh collides as its convex hull and a ring-shaped road mesh would be wrong.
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

import io
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import ArrayLike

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
from mjrace.tracks.track import Track

RGBA = tuple[float, float, float, float]


@dataclass(frozen=True)
class TrackMjcfConfig:
    """Sizes, resolutions and colours of the track model.

    Attributes:
        wall_height_m: wall height above the road surface.
        wall_thickness_m: wall thickness (the boxes extend outward from the boundary).
        wall_depth_m: how far the walls reach below the road surface (no gap at the bottom).
        wall_segment_length_m: longest wall box on a track of ``reference_width_m`` (straights).
        wall_sagitta_tol_m: largest allowed distance between a box chord and the boundary, on a
            track of ``reference_width_m`` (sets the box length in curves).
        wall_overlap_m: each box extends this far past both ends of its chord.
        reference_width_m: road width at which the two lengths above apply; wider tracks scale
            them by ``mean width / reference_width_m``.
        max_wall_segments_per_side: cap on boxes per side; if exceeded the lengths are scaled up.
        wall_sample_step_m: spacing of the dense boundary samples the chords are chosen from.
        wall_ray_mesh_length_m: each side's ray/visual wall mesh is split into pieces about this
            long (0: one mesh per side). ``mj_multiRay`` culls a geom by its bounding sphere
            against the lidar range, so short pieces spare every ray the triangles of the far
            parts of the track; one mesh per side made every ray test every wall triangle.
        road_plane_margin_m: the road plane extends this far beyond the track's bounding box.
        slab_length_m: length of a road slab along the centerline (elevation/banking only).
        slab_thickness_m: thickness of a road slab.
        slab_margin_m: slabs reach this far beyond the boundaries (under the walls).
        kerb_width_m: width of the kerb stripes inside each boundary (visual only).
        kerb_stripe_length_m: length of one red or white kerb stripe.
        visual_step_m: spacing along s of the road and kerb mesh vertices.
        max_visual_samples: cap on that sampling for long tracks.
        visual_lift_m: height of the road ribbon above the road surface (avoids z-fighting).
        line_width_m: width of the checkpoint markers.
        start_line_length_m: length along the road of the chequered start/finish band at
            ``s = 0`` (a white box with black squares on it; visual only, group ``GROUP_ROAD``,
            which lidar rays ignore).
        start_square_m: side of one square of the band, about (rounded so that whole squares
            fill the road width).
        checkpoint_spacing_m: spacing of the checkpoint markers along s (0: none).
        max_checkpoint_markers: cap on the number of checkpoint markers.
        road_rgba: asphalt colour.
        kerb_red_rgba: colour of the red kerb stripes.
        kerb_white_rgba: colour of the white kerb stripes.
        wall_rgba: wall colour.
        ground_rgba: colour of the ground plane.
        line_rgba: colour of the start/finish band (its white squares).
        start_square_rgba: colour of the band's dark squares.
        checkpoint_rgba: checkpoint marker colour.
        sky_top_rgb: colour of the sky straight up (the skybox texture ``"mjrace_sky"``, a
            gradient; without one the renderers show black above the horizon).
        sky_horizon_rgb: colour of the sky at and below the horizon.
        haze_rgba: colour the ground and sky fade to at the horizon (``visual.rgba.haze``).
        camera_fovy_deg: field of view of the overhead camera.
        camera_margin: the overhead camera frames the track's bounding box times this.
        light_height_m: height of the lights above the track (scaled by the track size).
        cast_shadows: shadows (the main cost of software rendering).
        timestep_s: physics step of a model made by :func:`build_track_spec`.
        offscreen_size: (width, height) of the offscreen buffer of such a model.
    """

    wall_height_m: float = 0.5
    wall_thickness_m: float = 0.3
    wall_depth_m: float = 0.2
    wall_segment_length_m: float = 2.0
    wall_sagitta_tol_m: float = 0.02
    wall_overlap_m: float = 0.05
    reference_width_m: float = 7.0
    max_wall_segments_per_side: int = 800
    wall_ray_mesh_length_m: float = 20.0
    wall_sample_step_m: float = 0.1
    road_plane_margin_m: float = 20.0
    slab_length_m: float = 2.0
    slab_thickness_m: float = 0.3
    slab_margin_m: float = 0.5
    kerb_width_m: float = 0.4
    kerb_stripe_length_m: float = 1.0
    visual_step_m: float = 0.5
    max_visual_samples: int = 6000
    visual_lift_m: float = 0.003
    line_width_m: float = 0.3
    start_line_length_m: float = 1.0
    start_square_m: float = 0.5
    checkpoint_spacing_m: float = 10.0
    max_checkpoint_markers: int = 200
    road_rgba: RGBA = (0.25, 0.25, 0.27, 1.0)
    kerb_red_rgba: RGBA = (0.8, 0.1, 0.1, 1.0)
    kerb_white_rgba: RGBA = (0.95, 0.95, 0.95, 1.0)
    wall_rgba: RGBA = (0.6, 0.62, 0.7, 1.0)
    ground_rgba: RGBA = (0.3, 0.5, 0.25, 1.0)
    line_rgba: RGBA = (1.0, 1.0, 1.0, 1.0)
    start_square_rgba: RGBA = (0.05, 0.05, 0.05, 1.0)
    checkpoint_rgba: RGBA = (0.2, 0.6, 1.0, 0.35)
    sky_top_rgb: tuple[float, float, float] = (0.33, 0.55, 0.85)
    sky_horizon_rgb: tuple[float, float, float] = (0.85, 0.9, 0.95)
    haze_rgba: RGBA = (0.85, 0.9, 0.95, 1.0)
    camera_fovy_deg: float = 45.0
    camera_margin: float = 1.1
    light_height_m: float = 50.0
    cast_shadows: bool = False
    timestep_s: float = 0.005
    offscreen_size: tuple[int, int] = (1280, 720)


@dataclass
class TrackGeoms:
    """Names of what :func:`add_track_to_spec` added, to resolve ids after compile.

    Attributes:
        road: collision road geoms (``["road"]`` or slabs ``road_{i}``).
        wall_left: left wall collision boxes, in order of s.
        wall_right: right wall collision boxes, in order of s.
        wall_left_visual: the left wall's ray/visual mesh geoms, in order of s.
        wall_right_visual: the right wall's ray/visual mesh geoms, in order of s.
        road_visual: road, kerb and ground visual geoms.
        start_line: the start/finish band (white box) at ``s = 0``.
        start_squares: the band's dark squares.
        checkpoints: checkpoint marker geoms.
        camera: the overhead camera.
        lights: light names.
        wall_left_s: ``(n, 2)`` start and end arc length of each left wall box.
        wall_right_s: ``(n, 2)`` start and end arc length of each right wall box.
    """

    road: list[str] = field(default_factory=list)
    wall_left: list[str] = field(default_factory=list)
    wall_right: list[str] = field(default_factory=list)
    wall_left_visual: list[str] = field(default_factory=list)
    wall_right_visual: list[str] = field(default_factory=list)
    road_visual: list[str] = field(default_factory=list)
    start_line: str = "start_line"
    start_squares: list[str] = field(default_factory=list)
    checkpoints: list[str] = field(default_factory=list)
    camera: str = "overhead"
    lights: list[str] = field(default_factory=list)
    wall_left_s: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    wall_right_s: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    @property
    def n_walls(self) -> int:
        return len(self.wall_left) + len(self.wall_right)

    def ids(self, model: mujoco.MjModel, names: list[str]) -> np.ndarray:
        """Geom ids of ``names`` in a compiled ``model``."""
        return np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names],
                        dtype=int)

    def wall_ids(self, model: mujoco.MjModel) -> np.ndarray:
        """Ids of all wall collision boxes (left then right)."""
        return self.ids(model, self.wall_left + self.wall_right)


# ---------------------------------------------------------------------- geometry helpers
def _surface(track: Track, s: np.ndarray, e: ArrayLike) -> np.ndarray:
    """3-D road surface points ``(..., 3)`` at Frenet ``(s, e)`` (xy exact to the widths)."""
    s = np.asarray(s, dtype=float)
    e = np.broadcast_to(np.asarray(e, dtype=float), s.shape)
    xy = track.to_cartesian(s, e)
    z = track.elevation(s) + e * np.tan(track.banking(s))
    return np.concatenate([xy, z[..., None]], axis=-1)


def _yaw_quat(yaw: float) -> list[float]:
    return [float(np.cos(0.5 * yaw)), 0.0, 0.0, float(np.sin(0.5 * yaw))]


def _mat_quat(r: np.ndarray) -> list[float]:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(r, dtype=float).reshape(9))
    return q.tolist()


def _width_scale(track: Track, cfg: TrackMjcfConfig) -> float:
    s = track.sample(1.0)
    mean_w = float(np.mean(track.width_left(s) + track.width_right(s)))
    return max(1.0, mean_w / cfg.reference_width_m)


def _chords(sigma: np.ndarray, theta: np.ndarray, lmax: float, tol: float) -> np.ndarray:
    """Greedy breakpoints: each chord at most ``lmax`` long with sagitta ``L dtheta / 8 <= tol``."""
    n = len(sigma) - 1
    idx = [0]
    i = 0
    while i < n:
        j_len = int(np.searchsorted(sigma, sigma[i] + lmax, side="right")) - 1
        # sagitta of an arc of length L turning by dtheta is about L * dtheta / 8
        hi = min(max(j_len, i + 1), n)
        cand = np.arange(i + 1, hi + 1)
        sag = (sigma[cand] - sigma[i]) * (theta[cand] - theta[i]) / 8.0
        ok = np.nonzero(sag <= tol)[0]
        j = int(cand[ok[-1]]) if len(ok) else i + 1
        # do not leave a sliver at the end
        if n - j < 2 and j != n:
            j = n
        idx.append(j)
        i = j
    return np.asarray(idx, dtype=int)


def wall_segments(
    track: Track, side: str, cfg: TrackMjcfConfig
) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Breakpoints of one wall: ``(s_break (k+1,), boundary points (k+1, 2))``, closed.

    A third item holds the dense samples the breakpoints index: ``(s, points, idx)``.
    """
    scale = _width_scale(track, cfg)
    step = max(cfg.wall_sample_step_m, track.length / 200000)
    s = np.append(track.sample(step), track.length)
    sign = 1.0 if side == "left" else -1.0
    w = track.width_left(s) if side == "left" else track.width_right(s)
    b = track.to_cartesian(s, sign * w)
    d = np.diff(b, axis=0)
    sigma = np.concatenate([[0.0], np.cumsum(np.linalg.norm(d, axis=1))])
    hd = np.arctan2(d[:, 1], d[:, 0])
    dth = np.abs(np.angle(np.exp(1j * np.diff(hd))))
    theta = np.concatenate([[0.0, 0.0], np.cumsum(dth)])
    lmax = cfg.wall_segment_length_m * scale
    tol = cfg.wall_sagitta_tol_m * scale
    for _ in range(20):
        idx = _chords(sigma, theta, lmax, tol)
        if len(idx) - 1 <= cfg.max_wall_segments_per_side:
            break
        lmax *= 1.3
        tol *= 1.6
    return s[idx], b[idx], (s, b, idx)


# ---------------------------------------------------------------------- meshes
def _strip_faces(n: int, closed: bool = True) -> np.ndarray:
    """Triangles of a strip between vertex rows ``a_k = 2k`` and ``b_k = 2k+1``."""
    k = np.arange(n if closed else n - 1)
    k1 = (k + 1) % n
    a, b, a1, b1 = 2 * k, 2 * k + 1, 2 * k1, 2 * k1 + 1
    return np.concatenate([np.stack([a, b, a1], 1), np.stack([b, b1, a1], 1)])


def _ribbon(p_left: np.ndarray, p_right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed ribbon between two ``(n, 3)`` rows, faces facing up when left is to the left."""
    v = np.empty((2 * len(p_left), 3))
    v[0::2] = p_left
    v[1::2] = p_right
    return v, _strip_faces(len(p_left))


def _pieces(p_left: np.ndarray, p_right: np.ndarray, mask: np.ndarray):
    """Separate quads between consecutive samples ``k, k+1`` where ``mask[k]`` (open strips)."""
    n = len(p_left)
    ks = np.nonzero(mask)[0]
    verts, faces = [], []
    for j, k in enumerate(ks):
        k1 = (k + 1) % n
        verts.append(np.stack([p_left[k], p_right[k], p_left[k1], p_right[k1]]))
        faces.append(4 * j + np.array([[0, 1, 2], [1, 3, 2]]))
    if not verts:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=int)
    return np.concatenate(verts), np.concatenate(faces)


def _wall_mesh_pieces(track: Track, s_b: np.ndarray, side: str, cfg: TrackMjcfConfig):
    """Inner face, top and outer face of one wall over the breakpoints, as open strips of about
    ``wall_ray_mesh_length_m`` each that together close the loop: a list of ``(v, f)``."""
    s = s_b[:-1]
    sign = 1.0 if side == "left" else -1.0
    w = track.width_left(s) if side == "left" else track.width_right(s)
    inner = _surface(track, s, sign * w)
    outer = _surface(track, s, sign * (w + cfg.wall_thickness_m))
    up = np.array([0.0, 0.0, 1.0])
    rows = np.stack([inner - cfg.wall_depth_m * up, inner + cfg.wall_height_m * up,
                     outer + cfg.wall_height_m * up, outer - cfg.wall_depth_m * up], axis=1)
    n = len(s)
    n_pieces = 1
    if cfg.wall_ray_mesh_length_m > 0:
        n_pieces = int(np.clip(round(track.length / cfg.wall_ray_mesh_length_m), 1, n))
    # piece j spans breakpoints starts[j] .. starts[j + 1] (the last one wraps to breakpoint 0)
    starts = np.unique(np.searchsorted(s, np.arange(n_pieces) * track.length / n_pieces))
    ends = np.append(starts[1:], n)
    pieces = []
    for a, b in zip(starts, ends):
        idx = np.arange(a, b + 1) % n
        v = rows[idx].reshape(-1, 3)  # vertex 4k + r for row k of the piece
        k = np.arange(len(idx) - 1)
        faces = []
        for r in range(3):
            p, q, p1, q1 = 4 * k + r, 4 * k + r + 1, 4 * (k + 1) + r, 4 * (k + 1) + r + 1
            faces += [np.stack([p, q, p1], 1), np.stack([q, q1, p1], 1)]
        f = np.concatenate(faces)
        pieces.append((v, f[:, ::-1] if side == "right" else f))
    return pieces


def _visual_s(track: Track, cfg: TrackMjcfConfig) -> np.ndarray:
    return track.sample(max(cfg.visual_step_m, track.length / cfg.max_visual_samples))


class _MeshSink:
    """Adds meshes to a spec either inline (user vertices) or as STL files for export."""

    def __init__(self, files: dict[str, bytes] | None) -> None:
        self.files = files

    def add(self, spec: mujoco.MjSpec, name: str, v: np.ndarray, f: np.ndarray) -> None:
        if self.files is None:
            m = spec.add_mesh(name=name, uservert=v.ravel().tolist(), userface=f.ravel().tolist())
        else:
            import trimesh  # only for export: importing it costs ~70 MB of RSS in every env process

            buf = io.BytesIO()
            trimesh.Trimesh(v, f, process=False).export(buf, file_type="stl")
            fname = f"{name}.stl"
            self.files[fname] = buf.getvalue()
            m = spec.add_mesh(name=name, file=fname)
        m.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL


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
            z = _surface(track, ss, sign * w)[:, 2]
            z_lo, z_hi = float(z.min()) - cfg.wall_depth_m, float(z.max()) + cfg.wall_height_m
        name = f"wall_{side}_{k}"
        spec.worldbody.add_geom(
            name=name, type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[float(centre_xy[0]), float(centre_xy[1]), 0.5 * (z_lo + z_hi)],
            quat=_yaw_quat(float(np.arctan2(u[1], u[0]))),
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


def _add_slabs(spec, track, cfg, geoms: TrackGeoms) -> None:
    """Convex road slabs: one tilted box per ``slab_length_m`` of centerline."""
    n = max(8, int(np.ceil(track.length / cfg.slab_length_m)))
    edges = np.linspace(0.0, track.length, n + 1)
    for k in range(n):
        sa, sb = edges[k], edges[k + 1]
        sm = 0.5 * (sa + sb)
        wl, wr = float(track.width_left(sm)), float(track.width_right(sm))
        p_a, p_b = _surface(track, np.array(sa), 0.0), _surface(track, np.array(sb), 0.0)
        tx = (p_b - p_a) / np.linalg.norm(p_b - p_a)
        ly = _surface(track, np.array(sm), 1.0) - _surface(track, np.array(sm), -1.0)
        ly -= tx * (ly @ tx)
        ly /= np.linalg.norm(ly)
        up = np.cross(tx, ly)
        kappa = float(np.max(np.abs(track.curvature(np.array([sa, sm, sb])))))
        w_out = max(wl, wr) + cfg.slab_margin_m
        half_len = 0.5 * (sb - sa) * (1.0 + kappa * w_out) + cfg.wall_overlap_m
        e_mid = 0.5 * (wl - wr)
        top = _surface(track, np.array(sm), e_mid)
        centre = top - 0.5 * cfg.slab_thickness_m * up
        name = f"road_{k}"
        spec.worldbody.add_geom(
            name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=centre.tolist(),
            quat=_mat_quat(np.stack([tx, ly, up], axis=1)),
            size=[half_len, 0.5 * (wl + wr) + cfg.slab_margin_m, 0.5 * cfg.slab_thickness_m],
            contype=GROUND_CONTYPE, conaffinity=GROUND_CONAFFINITY, group=GROUP_ROAD,
            material="mjrace_road", condim=1,
        )
        geoms.road.append(name)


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
    sink = _MeshSink(mesh_files)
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
        _add_slabs(spec, track, cfg, geoms)
        drop = 2.0 * cfg.wall_height_m + float(np.max(np.abs(np.tan(track.banking(s_all))))) * \
            float(np.max(track.width_left(s_all) + track.width_right(s_all)))
        wb.add_geom(name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE,
                    pos=[float(centre[0]), float(centre[1]), z_min - drop],
                    size=[float(half[0]), float(half[1]), 1.0], contype=0, conaffinity=0,
                    group=GROUP_ROAD, material="mjrace_ground")
        geoms.road_visual.append("ground")
    # ---- visual road and kerbs
    sv = _visual_s(track, cfg)
    lift = np.array([0.0, 0.0, cfg.visual_lift_m])
    wl, wr = track.width_left(sv), track.width_right(sv)
    v, f = _ribbon(_surface(track, sv, wl) + lift, _surface(track, sv, -wr) + lift)
    sink.add(spec, "road_visual", v, f)
    wb.add_geom(name="road_visual", type=mujoco.mjtGeom.mjGEOM_MESH, meshname="road_visual",
                contype=0, conaffinity=0, group=GROUP_ROAD, material="mjrace_road")
    geoms.road_visual.append("road_visual")
    stripe = (np.floor(sv / cfg.kerb_stripe_length_m).astype(int) % 2) == 0
    kw = cfg.kerb_width_m
    for colour, mask in (("red", stripe), ("white", ~stripe)):
        parts = [
            _pieces(_surface(track, sv, wl) + 2 * lift, _surface(track, sv, wl - kw) + 2 * lift,
                    mask),
            _pieces(_surface(track, sv, -wr + kw) + 2 * lift, _surface(track, sv, -wr) + 2 * lift,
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
        for k, (v, f) in enumerate(_wall_mesh_pieces(track, s_b, side, cfg)):
            name = f"wall_{side}_visual_{k}"
            sink.add(spec, name, v, f)
            wb.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, contype=0,
                        conaffinity=0, group=GROUP_WALL_RAY, material="mjrace_wall")
            names.append(name)
    # ---- markers
    def line(name: str, s: float, rgba: RGBA) -> None:
        wl0, wr0 = float(track.width_left(s)), float(track.width_right(s))
        p = _surface(track, np.array(s), 0.5 * (wl0 - wr0)) + 3 * lift
        wb.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=p.tolist(),
                    quat=_yaw_quat(float(track.heading(s))),
                    size=[0.5 * cfg.line_width_m, 0.5 * (wl0 + wr0), 0.002],
                    contype=0, conaffinity=0, group=GROUP_ROAD, rgba=list(rgba))

    # start/finish: a white band with dark squares on it, across the road at s = 0
    wl0, wr0 = float(track.width_left(0.0)), float(track.width_right(0.0))
    n_across = max(2, int(round((wl0 + wr0) / cfg.start_square_m)))
    n_along = max(1, int(round(cfg.start_line_length_m / cfg.start_square_m)))
    side_e, side_s = (wl0 + wr0) / n_across, cfg.start_line_length_m / n_along
    yaw0 = float(track.heading(0.0))
    t0 = np.array([np.cos(yaw0), np.sin(yaw0), 0.0])
    p0 = _surface(track, np.array(0.0), 0.5 * (wl0 - wr0)) + 3 * lift
    wb.add_geom(name="start_line", type=mujoco.mjtGeom.mjGEOM_BOX, pos=p0.tolist(),
                quat=_yaw_quat(yaw0), size=[0.5 * cfg.start_line_length_m, 0.5 * (wl0 + wr0), 0.002],
                contype=0, conaffinity=0, group=GROUP_ROAD, rgba=list(cfg.line_rgba))
    for a in range(n_along):
        for b in range(n_across):
            if (a + b) % 2:
                continue
            e = wl0 - (b + 0.5) * side_e
            ds = -0.5 * cfg.start_line_length_m + (a + 0.5) * side_s
            p = _surface(track, np.array(0.0), e) + ds * t0 + 4 * lift
            name = f"start_square_{len(geoms.start_squares)}"
            wb.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=p.tolist(),
                        quat=_yaw_quat(yaw0), size=[0.5 * side_s, 0.5 * side_e, 0.002],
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
    from mjrace.vehicle.callback import compile_spec  # a World's callback must be off to compile

    compile_spec(spec)
    xml = spec.to_xml()
    for fname, data in files.items():
        (out / fname).write_bytes(data)
    path = out / "track.xml"
    path.write_text(xml)
    return path
