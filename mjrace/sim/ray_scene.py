"""The lidar's ray scene: a small MuJoCo model holding only what lidar rays can hit.

``mj_multiRay`` on the race model pays, for every ray, a loop over all of the model's geoms
(hundreds of wall collision boxes the rays never test) and ray-mesh tests of ~20 m wall pieces
whose angular culling is poor (``mju_multiRayPrepare`` widens a geom's angular bounds by
``atan(max_half_size / distance)`` and gives up when the ray origin is inside the geom's box).
:class:`RayScene` compiles, once per :class:`~mjrace.sim.lidar.Lidar`, a model with only:

* the walls, as short mesh pieces cut from the race model's wall meshes
  (:data:`~mjrace.collision.GROUP_WALL_RAY`), by default only their inner faces, the ones a ray
  from the road reaches first (:attr:`RaySceneConfig.wall_faces`);
* one box per car, of the size of its chassis ray box, each on its own mocap body so that
  ``bodyexclude`` leaves out the casting car. Every scan copies the chassis boxes' poses from
  the race data (:meth:`RayScene.sync`).

The ranges equal the race model's to the last bit, because the golden races
(tests/test_golden.py) feed them to the policies: a re-compiled mesh is recentred in its own
inertial frame and stored in float32, which moves the hits by ~1e-7 m, enough to change a
race. So each piece gets, after the compile, the very float32 vertices and the frame of the race
mesh it was cut from, and the bounds the ray code culls with (``geom_size``, ``geom_aabb``,
``geom_rbound``, the mesh's bounding-volume tree) are recomputed for them, grown by
:attr:`RaySceneConfig.bound_pad_m`. Each triangle is then tested with the same numbers as in
the race model; only which triangles get tested differs.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from mjrace.collision import GROUP_CAR_RAY, GROUP_WALL_RAY
from mjrace.errors import ConfigError
from mjrace.mjutil import compile_spec
from mjrace.tracks.mjcf_geometry import WALL_FACE_INNER, WALL_FACE_TOP, wall_face_rows

HIT_NONE = 0
HIT_WALL = 1
HIT_OPPONENT = 2

WALL_FACES = ("auto", "inner", "all")

#: contype of the ray scene's geoms: non-zero only so that the compiler builds the bodies'
#: bounding-volume trees, without which mj_multiRay skips its angular culling (the scene is
#: never stepped, so nothing collides).
_RAY_CONTYPE = 1


@dataclass(frozen=True)
class RaySceneConfig:
    """How the lidar's ray scene cuts the walls.

    Attributes:
        wall_piece_length_m: each wall mesh of the race model (about
            ``TrackMjcfConfig.wall_ray_mesh_length_m`` long) is cut into pieces of whole wall
            segments about this long (at least one segment; 0: one piece per race mesh). Short
            pieces are culled better by ``mj_multiRay``'s angular bounds but each costs a
            per-ray test; measured in docs/envs.md (lidar section).
        wall_faces: which wall faces rays can hit: ``"inner"`` (the face towards the road, plus
            one top triangle per piece, whose corner keeps the piece from being planar, which
            MuJoCo's convex hull refuses), ``"all"`` (inner, top and outer faces, as the race
            model) or ``"auto"``: inner on a flat track, all where the track has elevation or
            banking. On a flat track every wall spans the same height band, so a ray from the
            road meets an inner face before any top or outer face; with elevation a ray can
            pass over a lower wall and meet the outside of another.
        bound_pad_m: how far the culling bounds of the pieces (geom box, bounding sphere, tree
            boxes) reach past their vertices, so that round-off in their centre/half-size form
            never culls a triangle the race model tests.
    """

    wall_piece_length_m: float = 0.0
    wall_faces: str = "auto"
    bound_pad_m: float = 1e-6

    def __post_init__(self) -> None:
        if not self.wall_piece_length_m >= 0:
            raise ConfigError(
                f"RaySceneConfig.wall_piece_length_m must be >= 0, got {self.wall_piece_length_m!r}"
            )
        if self.wall_faces not in WALL_FACES:
            raise ConfigError(
                f"RaySceneConfig.wall_faces must be one of {WALL_FACES}, got {self.wall_faces!r}"
            )
        if not self.bound_pad_m >= 0:
            raise ConfigError(f"RaySceneConfig.bound_pad_m must be >= 0, got {self.bound_pad_m!r}")


@dataclass(frozen=True)
class _Piece:
    """One wall piece of the ray scene: faces of race geom ``source`` over vertices ``vidx``."""

    source: int
    vidx: np.ndarray
    faces: np.ndarray


def _resolve_faces(world, config: RaySceneConfig) -> str:
    if config.wall_faces != "auto":
        return config.wall_faces
    track = world.track
    return "inner" if track is None or track.is_flat else "all"


def _chunks(seg_len: np.ndarray, length_m: float) -> list[np.ndarray]:
    """Consecutive segment indices, greedily grouped to at most ``length_m`` (>= 1 segment)."""
    n = len(seg_len)
    if length_m <= 0:
        return [np.arange(n)]
    out, start, acc = [], 0, 0.0
    for k in range(n):
        if k > start and acc + seg_len[k] > length_m:
            out.append(np.arange(start, k))
            start, acc = k, 0.0
        acc += seg_len[k]
    out.append(np.arange(start, n))
    return out


def _wall_pieces(model: mujoco.MjModel, geom: int, faces_kind: str, length_m: float) -> list[_Piece]:
    """Cut race wall mesh geom ``geom`` into :class:`_Piece` s (faces as in the race model)."""
    mesh = int(model.geom_dataid[geom])
    fa, fn = int(model.mesh_faceadr[mesh]), int(model.mesh_facenum[mesh])
    va, vn = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
    face = model.mesh_face[fa : fa + fn]
    vert = model.mesh_vert[va : va + vn].astype(float)
    surface, segment = wall_face_rows(fn)
    inner = surface == WALL_FACE_INNER
    # the chord of a segment: first and last vertex of its first inner triangle
    first = np.nonzero(inner)[0][: segment.max() + 1]
    seg_len = np.linalg.norm(vert[face[first, 0]] - vert[face[first, 2]], axis=1)
    pieces = []
    for segs in _chunks(seg_len, length_m):
        in_chunk = np.isin(segment, segs)
        if faces_kind == "all":
            keep = in_chunk
        else:
            keep = in_chunk & inner
            keep[np.nonzero(in_chunk & (surface == WALL_FACE_TOP))[0][0]] = True  # the sliver
        f = face[keep]
        vidx, local = np.unique(f.ravel(), return_inverse=True)
        pieces.append(_Piece(geom, vidx, local.reshape(-1, 3).astype(np.int32)))
    return pieces


class RayScene:
    """The ray scene of a :class:`~mjrace.sim.world.World` (see the module docstring).

    Args:
        world: uses ``model``, ``data``, ``track``, ``ray_wall_geom_ids`` and
            ``chassis_geom_ids``.
        config: how the walls are cut.

    Attributes:
        model, data: the ray scene (cast ``mj_multiRay`` on these).
        body_ids: ``(n_cars,)`` the cars' bodies in :attr:`model` (``bodyexclude``).
        geom_class: ``(model.ngeom + 1,)`` hit class by ray-scene geom id; the last entry (geom
            id -1, no hit) reads ``HIT_NONE``.
        wall_faces: the faces kept, ``"inner"`` or ``"all"`` (``config.wall_faces`` resolved).
        n_wall_pieces: wall mesh geoms in :attr:`model`.
    """

    def __init__(self, world, config: RaySceneConfig | None = None) -> None:
        self.config = config or RaySceneConfig()
        self._world = world
        src = world.model
        self.wall_faces = _resolve_faces(world, self.config)
        pieces = [p for g in np.asarray(world.ray_wall_geom_ids, dtype=int)
                  for p in _wall_pieces(src, int(g), self.wall_faces,
                                        self.config.wall_piece_length_m)]  # fmt: skip
        self._chassis = np.asarray(world.chassis_geom_ids, dtype=int)
        self.n_wall_pieces = len(pieces)
        # the race model's static wall frames, from a fresh kinematics pass
        src_data = mujoco.MjData(src)
        mujoco.mj_kinematics(src, src_data)
        self.model = self._compile(src, src_data, pieces)
        self._restore_race_frames(src, src_data, pieces)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, self.data)
        n = self.n_wall_pieces
        # the walls' frames as the race data has them (mj_kinematics above computed the same)
        sources = [p.source for p in pieces]
        self.data.geom_xpos[:n] = src_data.geom_xpos[sources]
        self.data.geom_xmat[:n] = src_data.geom_xmat[sources]
        self._boxes = slice(n, n + len(self._chassis))
        self.body_ids = np.asarray(self.model.geom_bodyid[self._boxes], dtype=int)
        cls = np.zeros(self.model.ngeom + 1, dtype=np.int8)
        cls[:n] = HIT_WALL
        cls[self._boxes] = HIT_OPPONENT
        cls[-1] = HIT_NONE
        self.geom_class = cls
        self.sync()

    # ------------------------------------------------------------------ build
    def _compile(self, src: mujoco.MjModel, src_data: mujoco.MjData,
                 pieces: list[_Piece]) -> mujoco.MjModel:  # fmt: skip
        """The scene's spec: the pieces at their world coordinates, then one box per car."""
        spec = mujoco.MjSpec()
        spec.modelname = "mjrace_ray_scene"
        for i, p in enumerate(pieces):
            g = p.source
            mesh = int(src.geom_dataid[g])
            local = src.mesh_vert[int(src.mesh_vertadr[mesh]) + p.vidx].astype(float)
            world_v = local @ src_data.geom_xmat[g].reshape(3, 3).T + src_data.geom_xpos[g]
            m = spec.add_mesh(name=f"wall_{i}", uservert=world_v.ravel().tolist(),
                              userface=p.faces.ravel().tolist())  # fmt: skip
            m.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
            spec.worldbody.add_geom(name=f"wall_{i}", type=mujoco.mjtGeom.mjGEOM_MESH,
                                    meshname=f"wall_{i}", contype=_RAY_CONTYPE, conaffinity=0,
                                    group=GROUP_WALL_RAY)  # fmt: skip
        for c, g in enumerate(self._chassis):
            # mocap: a body of its own (bodyexclude) that the compiler never fuses with the world
            body = spec.worldbody.add_body(name=f"car_{c}", mocap=True)
            body.add_geom(name=f"car_{c}", type=mujoco.mjtGeom.mjGEOM_BOX,
                          size=src.geom_size[g].tolist(), contype=_RAY_CONTYPE, conaffinity=0,
                          group=GROUP_CAR_RAY)  # fmt: skip
        return compile_spec(spec)

    def _restore_race_frames(self, src: mujoco.MjModel, src_data: mujoco.MjData,
                             pieces: list[_Piece]) -> None:  # fmt: skip
        """Give each piece its race mesh's float32 vertices and frame, and bounds to match."""
        m = self.model
        pad = self.config.bound_pad_m
        for i, p in enumerate(pieces):
            mesh = int(m.geom_dataid[i])
            va, vn = int(m.mesh_vertadr[mesh]), int(m.mesh_vertnum[mesh])
            fa, fn = int(m.mesh_faceadr[mesh]), int(m.mesh_facenum[mesh])
            if vn != len(p.vidx) or not np.array_equal(m.mesh_face[fa : fa + fn], p.faces):
                raise RuntimeError(
                    f"ray scene: MuJoCo changed the vertices or faces of wall piece {i} at compile"
                )
            src_mesh = int(src.geom_dataid[p.source])
            vert = src.mesh_vert[int(src.mesh_vertadr[src_mesh]) + p.vidx]
            m.mesh_vert[va : va + vn] = vert
            m.geom_pos[i] = src.geom_pos[p.source]  # static: frame = these, as in the race
            m.geom_quat[i] = src.geom_quat[p.source]
            v = vert.astype(float)
            lo, hi = v.min(axis=0) - pad, v.max(axis=0) + pad
            m.geom_aabb[i] = np.concatenate([(lo + hi) / 2, (hi - lo) / 2 + pad])
            corners = np.stack(np.meshgrid(*zip(lo, hi), indexing="ij"), -1).reshape(-1, 3)
            m.geom_rbound[i] = float(np.linalg.norm(corners, axis=1).max()) + pad
            m.geom_size[i] = np.maximum(np.abs(lo), np.abs(hi)) + pad
            self._refit_tree(int(m.mesh_bvhadr[mesh]), int(m.mesh_bvhnum[mesh]), v, p.faces, pad)
        root = int(m.body_bvhadr[0])
        if root >= 0:  # the world body's sphere test: room for the float32 round-off of the move
            m.bvh_aabb[root, 3:] += pad + 1e-6 * np.abs(m.bvh_aabb[root]).max()

    def _refit_tree(self, adr: int, num: int, vert: np.ndarray, faces: np.ndarray,
                    pad: float) -> None:  # fmt: skip
        """Recompute the boxes of a mesh's bounding-volume tree (``mj_rayMesh`` walks it) for
        the restored vertices, keeping the tree's shape: leaves bound their face, inner nodes
        their children."""
        m = self.model
        child = m.bvh_child[adr : adr + num]
        leaf = m.bvh_nodeid[adr : adr + num]
        lo = np.full((num, 3), np.inf)
        hi = np.full((num, 3), -np.inf)
        order, stack = [], [0]
        while stack:  # parents before children; refit in reverse
            node = stack.pop()
            order.append(node)
            stack += [int(c) for c in child[node] if c >= 0 and leaf[node] < 0]
        for node in reversed(order):
            if leaf[node] >= 0:
                tri = vert[faces[leaf[node]]]
                lo[node], hi[node] = tri.min(axis=0), tri.max(axis=0)
            else:
                kids = [int(c) for c in child[node] if c >= 0]
                lo[node], hi[node] = lo[kids].min(axis=0), hi[kids].max(axis=0)
        box = m.bvh_aabb[adr : adr + num]
        box[:, :3] = (lo + hi) / 2
        box[:, 3:] = (hi - lo) / 2 + pad

    # ------------------------------------------------------------------ per scan
    def sync(self) -> None:
        """Copy the cars' chassis ray-box poses from the race data (before every cast).

        The poses are written straight into ``geom_xpos``/``geom_xmat`` (and the body's
        ``xipos``, the centre of its bounding sphere): the same numbers as in the race data,
        and no ``mj_kinematics``. The walls keep the static frames set at build.
        """
        src, d = self._world.data, self.data
        pos = src.geom_xpos[self._chassis]
        d.geom_xpos[self._boxes] = pos
        d.geom_xmat[self._boxes] = src.geom_xmat[self._chassis]
        d.xipos[self.body_ids] = pos
