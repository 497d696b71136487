"""The road under each wheel of a car on a track with elevation or banking: a tangent plane.

On a flat track the cars' support spheres stand on one plane. A 3-D road cannot be one MuJoCo
geom: MuJoCo collides a mesh as its convex hull, so the road is built of convex pieces
(:mod:`mjrace.tracks.mjcf`), and a sphere that rolls across the joint of two pieces meets the
edge of the next one for a step ("internal edge" contacts: a normal tilted backwards, a
spike of force), and the hulls' tops kink along their diagonals. A car without suspension
bounces on them: on generated tracks with 2 m of elevation and 6 degrees of banking, an axle of
``lqr``'s car had no support contact in 21-25 % of its control steps, with peaks of 4-27 times
its static load, and was thrown off the road (docs/tracks.md). A height field is worse (35 % on
a flat one, 53 % on a 6 % grade).

:class:`RoadContact` gives every support sphere its own plane instead (a mocap body with a plane
geom and one explicit contact pair, so that nothing else touches it), placed before every
control step tangent to the analytic road surface of the track (:meth:`Track.surface_frames`: the
centerline spline, z(s) and bank(s)) under where the support will be half-way through the
step. The road a car feels is then as smooth as the track's own splines: no joints, no kinks.
The plane under a support follows the branch of the track the car is on (each support keeps its
own arc-length hint, started from the heading-aware projection), so a car under a bridge is
held by the lower road and a car on the deck by the deck. The road pieces stay in the model as
what a renderer, an exported MJCF or a user's own simulation collides with; the cars' supports
do not touch them.

Between two placements (one control step, 20 ms) a plane stays put: its height error at the
support is the road's curvature times the distance travelled squared, under a millimetre at
20 m/s on the generated 3-D tracks. A ``mujoco.rollout`` or viewer that steps the data without
:meth:`World.advance` leaves the planes where they were (the car then drives on the last
tangent planes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from mjrace.tracks.track import Track

#: What :class:`~mjrace.sim.world.WorldOptions` ``road_contact`` can be.
ROAD_CONTACTS = ("auto", "planes", "mesh")


@dataclass(frozen=True)
class RoadContactConfig:
    """How the tangent planes are placed.

    Attributes:
        lead_fraction: each plane is placed under where the support will be after this fraction
            of the control step (at its current velocity): 0.5 halves the largest height error
            over the step against placing it where the support is now.
        plane_size_m: half size of the (hidden) plane geoms as MuJoCo draws them; a plane
            collides as an infinite one whatever its size.
    """

    lead_fraction: float = 0.5
    plane_size_m: float = 2.0


def uses_planes(mode: str, track: Track | None) -> bool:
    """Whether a world of ``track`` puts its cars' supports on tangent planes."""
    if mode not in ROAD_CONTACTS:
        raise ValueError(f"unknown road_contact {mode!r}; valid: {', '.join(ROAD_CONTACTS)}")
    if track is None or track.is_flat:
        return False
    return mode in ("auto", "planes")


def plane_body(car_prefix: str, wheel: str) -> str:
    """Name of the mocap body of the plane under one support (its geom: ``<body>_plane``)."""
    return f"{car_prefix}_road_{wheel}"


def add_planes(
    spec: mujoco.MjSpec, supports: list[str], bodies: list[str], solref: tuple[float, float],
    cfg: RoadContactConfig, group: int,
) -> None:
    """One mocap body with a plane per support and the contact pair that joins them."""
    for support, body in zip(supports, bodies):
        b = spec.worldbody.add_body(name=body, mocap=True)
        geom = f"{body}_plane"
        b.add_geom(name=geom, type=mujoco.mjtGeom.mjGEOM_PLANE,
                   size=[cfg.plane_size_m, cfg.plane_size_m, 1.0], contype=0, conaffinity=0,
                   group=group, rgba=[0.2, 0.9, 0.2, 0.2])  # fmt: skip
        spec.add_pair(name=f"{body}_pair", geomname1=support, geomname2=geom, condim=1,
                      solref=list(solref))  # fmt: skip


class RoadContact:
    """Places the tangent planes of one world's cars (see the module docstring).

    Args:
        track: the track (with elevation or banking).
        model: the compiled world model.
        support_geoms: ``(n_cars, 4)`` geom ids of the support spheres.
        plane_bodies: ``(n_cars, 4)`` body ids of their planes (mocap bodies).
        dof_adr: first dof of each car's free joint.
        control_dt: the control step (s).
        config: placement settings.
    """

    def __init__(
        self, track: Track, model: mujoco.MjModel, support_geoms: np.ndarray,
        plane_bodies: np.ndarray, dof_adr: np.ndarray, control_dt: float,
        config: RoadContactConfig | None = None,
    ) -> None:  # fmt: skip
        self.track = track
        self.config = config or RoadContactConfig()
        self.support_geoms = np.asarray(support_geoms, dtype=int).ravel()
        self.mocap_ids = np.array([model.body_mocapid[b] for b in np.ravel(plane_bodies)], dtype=int)
        if (self.mocap_ids < 0).any():
            raise ValueError("road planes must be mocap bodies")
        per_car = np.asarray(support_geoms).shape[1]
        self._dofs = np.repeat(np.asarray(dof_adr, dtype=int), per_car)
        self._per_car = per_car
        self._lead = self.config.lead_fraction * control_dt
        self._hint: list[float] | None = None
        #: ``(n_supports, 2)`` Frenet ``(s, e)`` of the points the planes touch, last placement
        self.frenet = np.zeros((self.support_geoms.size, 2))

    def reset(self) -> None:
        """Forget the supports' branches (the next :meth:`place` projects them afresh)."""
        self._hint = None

    def place(self, data: mujoco.MjData, yaw: np.ndarray | None = None) -> None:
        """Put every plane tangent to the road under its support, ``lead`` seconds ahead.

        ``yaw`` (one per car) is used on the first placement after :meth:`reset`: the
        supports are projected onto the branch the car points along."""
        p = data.geom_xpos[self.support_geoms, :2] + self._lead * data.qvel[self._dofs[:, None] + np.arange(2)]
        if not np.isfinite(p).all():
            return  # a diverged car: the World ends its episode; nothing to hold up
        tr = self.track
        if self._hint is None:
            yaws = None if yaw is None else np.repeat(np.asarray(yaw, dtype=float), self._per_car)
            s, e = tr.to_frenet(p, yaw=yaws)
            se = list(zip(np.ravel(s).tolist(), np.ravel(e).tolist()))
        else:
            se = [tr.project_near(x, y, h) for (x, y), h in zip(p.tolist(), self._hint)]
        self._hint = [a for a, _ in se]
        frames = np.array([tr.surface_frame(a, b) for a, b in se])
        self.frenet[:] = se
        data.mocap_pos[self.mocap_ids] = frames[:, :3]
        data.mocap_quat[self.mocap_ids] = quat_z_to(frames[:, 3:])


def quat_z_to(normal: np.ndarray) -> np.ndarray:
    """``(n, 4)`` quaternions (w, x, y, z) of the shortest rotations taking +z to the unit
    vectors ``normal`` ``(n, 3)`` (all pointing up: the road is never vertical)."""
    nx, ny, nz = normal[:, 0], normal[:, 1], normal[:, 2]
    # half-way vector between z and n: q = (1 + nz, -ny, nx, 0) normalised
    w = 1.0 + nz
    q = np.stack([w, -ny, nx, np.zeros_like(nz)], axis=1)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def tilt_quat(normal: tuple[float, float, float], yaw: float) -> list[float]:
    """The orientation of a car standing on a surface with ``normal``, heading ``yaw`` (the
    yaw rotation, then the tilt that takes +z to the normal)."""
    q_tilt = quat_z_to(np.array([normal], dtype=float))[0]
    cw, sw = math.cos(yaw / 2.0), math.sin(yaw / 2.0)
    a = q_tilt
    # Hamilton product q_tilt * q_yaw, q_yaw = (cw, 0, 0, sw)
    return [a[0] * cw - a[3] * sw, a[1] * cw + a[2] * sw, a[2] * cw - a[1] * sw, a[3] * cw + a[0] * sw]
