"""Geometry of the track model: surface points, wall chords and the visual mesh pieces.

Pure numpy on a :class:`~mjrace.tracks.track.Track`; :mod:`mjrace.tracks.mjcf` turns the result
into geoms and meshes of an ``MjSpec``.
"""

from __future__ import annotations

import io

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from mjrace.tracks.mjcf_config import TrackMjcfConfig
from mjrace.tracks.track import Track


# ---------------------------------------------------------------------- geometry helpers
def surface_points(track: Track, s: np.ndarray, e: ArrayLike) -> np.ndarray:
    """3-D road surface points ``(..., 3)`` at Frenet ``(s, e)`` (xy exact to the widths)."""
    s = np.asarray(s, dtype=float)
    e = np.broadcast_to(np.asarray(e, dtype=float), s.shape)
    xy = track.to_cartesian(s, e)
    z = track.elevation(s) + e * np.tan(track.banking(s))
    return np.concatenate([xy, z[..., None]], axis=-1)


def yaw_quat(yaw: float) -> list[float]:
    return [float(np.cos(0.5 * yaw)), 0.0, 0.0, float(np.sin(0.5 * yaw))]


def width_scale(track: Track, cfg: TrackMjcfConfig) -> float:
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
    scale = width_scale(track, cfg)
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


def ribbon_mesh(p_left: np.ndarray, p_right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed ribbon between two ``(n, 3)`` rows, faces facing up when left is to the left."""
    v = np.empty((2 * len(p_left), 3))
    v[0::2] = p_left
    v[1::2] = p_right
    return v, _strip_faces(len(p_left))


def mesh_pieces(p_left: np.ndarray, p_right: np.ndarray, mask: np.ndarray):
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


#: Faces of a wall mesh piece by the wall surface they belong to (:func:`wall_face_rows`).
WALL_FACE_INNER, WALL_FACE_TOP, WALL_FACE_OUTER = 0, 1, 2


def wall_face_rows(n_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """Which surface and which segment each face of a :func:`wall_mesh_pieces` piece is on.

    The layout is fixed by :func:`wall_mesh_pieces`: for each surface (inner, top, outer) one
    triangle per segment, then the second triangle per segment. MuJoCo keeps the face order of a
    mesh, so the lidar's ray scene (:mod:`mjrace.sim.ray_scene`) reads a compiled piece's faces
    with this instead of guessing the surfaces from the geometry.

    Returns:
        ``(surface, segment)``, each ``(n_faces,)``: ``WALL_FACE_INNER``, ``WALL_FACE_TOP`` or
        ``WALL_FACE_OUTER``, and the index of the segment (breakpoint interval) in the piece.
    """
    n_seg, rem = divmod(int(n_faces), 6)
    if rem or n_seg < 1:
        raise ValueError(f"a wall mesh piece has 6 faces per segment, got {n_faces}")
    surface = np.repeat([WALL_FACE_INNER, WALL_FACE_TOP, WALL_FACE_OUTER], 2 * n_seg)
    return surface, np.tile(np.arange(n_seg), 6)


def wall_mesh_pieces(track: Track, s_b: np.ndarray, side: str, cfg: TrackMjcfConfig):
    """Inner face, top and outer face of one wall over the breakpoints, as open strips of about
    ``wall_ray_mesh_length_m`` each that together close the loop: a list of ``(v, f)``.

    Vertex ``4k + r`` is row ``r`` (inner bottom, inner top, outer top, outer bottom) of the
    piece's breakpoint ``k``; the face order is :func:`wall_face_rows`'."""
    s = s_b[:-1]
    sign = 1.0 if side == "left" else -1.0
    w = track.width_left(s) if side == "left" else track.width_right(s)
    inner = surface_points(track, s, sign * w)
    outer = surface_points(track, s, sign * (w + cfg.wall_thickness_m))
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
        for r in (WALL_FACE_INNER, WALL_FACE_TOP, WALL_FACE_OUTER):  # rows r, r + 1 of vertices
            p, q, p1, q1 = 4 * k + r, 4 * k + r + 1, 4 * (k + 1) + r, 4 * (k + 1) + r + 1
            faces += [np.stack([p, q, p1], 1), np.stack([q, q1, p1], 1)]
        f = np.concatenate(faces)
        pieces.append((v, f[:, ::-1] if side == "right" else f))
    return pieces


def visual_samples(track: Track, cfg: TrackMjcfConfig) -> np.ndarray:
    return track.sample(max(cfg.visual_step_m, track.length / cfg.max_visual_samples))


class MeshSink:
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
