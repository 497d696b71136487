"""The MuJoCo car: a free chassis whose horizontal forces all come from the tire callback.

One car is one free body whose origin is its centre of mass, with an explicit inertial
(mass ``m``, yaw inertia ``I_z``; roll and pitch inertia of a uniform box). Four frictionless
spheres (condim 1, higher priority than the road so that their condim wins) at the wheel
centres carry it vertically, so MuJoCo's contacts add no horizontal force and no yaw moment: the
tire model of eq. 2 is the only horizontal force. A hidden box (group ``GROUP_CAR_RAY``) collides
with walls and other cars and is what lidar rays see; visual geoms (body, cabin, wheels) never
collide. Sites mark the axles and the lidar origins (one site per ray, its z axis along the ray).

The driver's inputs are two MuJoCo actuators per car, ``car{index}_throttle`` (``d``) and
``car{index}_steer`` (steering normalised by ``delta_max``), both with ``ctrlrange``
:data:`CTRL_RANGE` and *no force of their own* (gain, bias and gear 0, no activation state): they
only carry ``data.ctrl``, which the tire callback (:mod:`mjrace.vehicle.callback`) reads every
physics step. So ``data.ctrl`` drives the car from any MuJoCo tool (viewer sliders, ``mj_step``
loops) while eq. 2 stays the only horizontal force.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from mjrace import collision as col
from mjrace.vehicle.params import CarParams


@dataclass(frozen=True)
class LidarLayout:
    """The lidar fan: ``n_rays`` rays in the car's horizontal plane from ``+fov/2`` (left)
    to ``-fov/2`` (right), ray 0 leftmost, matching the paper ("from the extreme left to the
    right")."""

    n_rays: int = 32
    """Number of rays."""
    fov: float = math.pi
    """Angular span (rad) from the leftmost to the rightmost ray; pi = left to right."""
    height_fraction: float = 0.5
    """Ray height as a fraction of the chassis box height (0.5: the middle of the box)."""
    rangefinders: bool = False
    """Also add MuJoCo rangefinder sensors (computed every physics step: off by default;
    the environment casts rays with mj_multiRay at the control rate instead)."""

    def __post_init__(self) -> None:
        if int(self.n_rays) != self.n_rays or self.n_rays < 1:
            raise ValueError(f"LidarLayout.n_rays must be a positive integer, got {self.n_rays!r}")
        if not (0.0 <= self.fov <= 2.0 * math.pi):
            raise ValueError(f"LidarLayout.fov must be in [0, 2 pi], got {self.fov!r}")

    def angles(self) -> np.ndarray:
        """Ray angles (rad) in the body frame, counter-clockwise from the heading, left first."""
        if self.n_rays == 1:
            return np.zeros(1)
        return np.linspace(self.fov / 2.0, -self.fov / 2.0, self.n_rays)


@dataclass(frozen=True)
class CarLook:
    """Rendering-only choices for the car (cameras, colours)."""

    chase_distance: float = 3.5
    """Chase camera distance behind the centre of mass, in car lengths."""
    chase_height: float = 1.3
    """Chase camera height above the centre of mass, in car lengths."""
    chase_pitch: float = 0.3
    """Chase camera downward pitch (rad)."""
    onboard_pitch: float = 0.08
    """Onboard camera downward pitch (rad)."""
    fovy: float = 60.0
    """Vertical field of view of both cameras (deg)."""
    clearance: float = 0.35
    """Chassis box bottom above the ground, in wheel radii."""
    colors: tuple[tuple[float, float, float, float], ...] = (
        (0.85, 0.15, 0.1, 1.0),
        (0.1, 0.35, 0.85, 1.0),
        (0.95, 0.75, 0.1, 1.0),
        (0.2, 0.7, 0.25, 1.0),
        (0.6, 0.2, 0.7, 1.0),
        (0.9, 0.45, 0.1, 1.0),
    )
    """Body colours, cycled by car index."""
    wheel_rgba: tuple[float, float, float, float] = (0.08, 0.08, 0.08, 1.0)
    """Wheel colour."""
    support_solref: tuple[float, float] = (0.02, 1.0)
    """solref of the support-sphere contacts (time constant s, damping ratio)."""


#: ``ctrlrange`` of both car actuators: the action convention (throttle, normalised steering).
CTRL_RANGE = (-1.0, 1.0)

#: Actuators of one car in ``data.ctrl`` order (consecutive entries, throttle first).
ACTUATORS = ("throttle", "steer")

#: Wheel order in every per-wheel array: front-left, front-right, rear-left, rear-right.
WHEELS = ("fl", "fr", "rl", "rr")


@dataclass
class CarNames:
    """Names of one car's elements in the compiled model (ids are looked up once by World)."""

    body: str
    joint: str
    chassis: str
    supports: list[str] = field(default_factory=list)
    load_sensors: list[str] = field(default_factory=list)
    """Touch sensors under the supports (``add_car(load_sensors=True)`` only)."""
    wheels: list[str] = field(default_factory=list)
    lidar_sites: list[str] = field(default_factory=list)
    front_axle: str = ""
    rear_axle: str = ""
    cameras: list[str] = field(default_factory=list)
    throttle: str = ""
    """Throttle actuator (``ctrl`` = ``d``)."""
    steer: str = ""
    """Steering actuator (``ctrl`` = steering / ``delta_max``, positive left)."""


def _quat_z_to(direction_angle: float, pitch: float = 0.0) -> np.ndarray:
    """Quaternion turning the z axis to the horizontal direction ``direction_angle``
    (tilted down by ``pitch``)."""
    q_y = np.array([math.cos((math.pi / 2 + pitch) / 2), 0.0, math.sin((math.pi / 2 + pitch) / 2), 0.0])
    q_z = np.array([math.cos(direction_angle / 2), 0.0, 0.0, math.sin(direction_angle / 2)])
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, q_z, q_y)
    return out


def _camera_quat(pitch: float) -> np.ndarray:
    """Quaternion of a camera looking along body +x, pitched down by ``pitch``
    (MuJoCo cameras look along -z with y up)."""
    sa, ca = math.sin(pitch), math.cos(pitch)
    x_axis = np.array([0.0, -1.0, 0.0])
    y_axis = np.array([sa, 0.0, ca])
    z_axis = np.cross(x_axis, y_axis)
    mat = np.column_stack([x_axis, y_axis, z_axis]).ravel()
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, mat)
    return q


#: Base orientation of a wheel cylinder: its axis (z) along the body y axis.
WHEEL_BASE_QUAT = np.array([math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0])


def wheel_positions(p: CarParams) -> np.ndarray:
    """Wheel centres in the body frame (origin at the centre of mass), order :data:`WHEELS`."""
    z = -p.cg_height + p.wheel_radius
    half = p.track_width / 2.0
    return np.array([[p.l_f, half, z], [p.l_f, -half, z], [-p.l_r, half, z], [-p.l_r, -half, z]])


def body_inertia(p: CarParams) -> list[float]:
    """Principal inertia ``(I_xx, I_yy, I_z)``: roll and pitch of a uniform box of the car's
    size, scaled so that its yaw inertia is ``I_z`` (keeps the triangle inequality that MuJoCo
    checks; roll and pitch hardly matter on four supports)."""
    l2, w2, h2 = p.length**2, p.width**2, p.height**2
    scale = p.I_z / (p.m * (l2 + w2) / 12.0)
    return [scale * p.m * (w2 + h2) / 12.0, scale * p.m * (l2 + h2) / 12.0, p.I_z]


def chassis_box(p: CarParams, look: CarLook) -> tuple[np.ndarray, np.ndarray]:
    """Centre and half-sizes of the chassis collision box in the body frame."""
    bottom = -p.cg_height + look.clearance * p.wheel_radius
    half = np.array([p.length / 2.0, p.width / 2.0, p.height / 2.0])
    centre = np.array([(p.l_f - p.l_r) / 2.0, 0.0, bottom + half[2]])
    return centre, half


def _add_input(spec: mujoco.MjSpec, name: str, joint: str) -> None:
    """A forceless actuator ``name`` on ``joint``: it carries a ``ctrl`` in :data:`CTRL_RANGE`
    (clamped by MuJoCo for its own use) and adds exactly zero to ``qfrc_actuator``."""
    spec.add_actuator(
        name=name, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT, gear=[0.0] * 6,
        dyntype=mujoco.mjtDyn.mjDYN_NONE, gaintype=mujoco.mjtGain.mjGAIN_FIXED,
        gainprm=[0.0] * 10, biastype=mujoco.mjtBias.mjBIAS_NONE, biasprm=[0.0] * 10,
        ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE, ctrlrange=list(CTRL_RANGE),
    )  # fmt: skip


def add_car(
    spec: mujoco.MjSpec,
    params: CarParams,
    index: int,
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ground_z: float = 0.0,
    lidar: LidarLayout | None = None,
    look: CarLook | None = None,
    load_sensors: bool = False,
) -> CarNames:
    """Add car ``index`` (elements named ``car{index}_*``) to ``spec`` at ``(x, y, yaw)``, with
    its two input actuators (:data:`ACTUATORS`, consecutive in ``data.ctrl``).

    ``load_sensors`` adds a touch sensor under each support (``car{index}_load_{wheel}``, in
    :data:`WHEELS` order, consecutive in ``sensordata``): the normal force of the road on it,
    what the load-sensitive tire reads (:class:`~mjrace.vehicle.callback.TireForces`)."""
    lidar = lidar or LidarLayout()
    look = look or CarLook()
    p = params
    pre = f"car{index}"
    x, y, yaw = pose
    body = spec.worldbody.add_body(name=pre)
    body.pos = [x, y, ground_z + p.cg_height]
    body.quat = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    body.explicitinertial = True
    body.mass = p.m
    body.ipos = [0.0, 0.0, 0.0]
    body.inertia = body_inertia(p)
    joint = body.add_freejoint(name=f"{pre}_free")
    del joint
    names = CarNames(body=pre, joint=f"{pre}_free", chassis=f"{pre}_chassis")

    centre, half = chassis_box(p, look)
    body.add_geom(
        name=names.chassis, type=mujoco.mjtGeom.mjGEOM_BOX, size=half, pos=centre,
        contype=col.CHASSIS_CONTYPE, conaffinity=col.CHASSIS_CONAFFINITY,
        group=col.GROUP_CAR_RAY, rgba=[0.5, 0.5, 0.5, 0.3], mass=0.0, density=0.0,
    )  # fmt: skip
    color = look.colors[index % len(look.colors)]
    body.add_geom(
        name=f"{pre}_body", type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[half[0] * 0.98, half[1] * 0.9, half[2] * 0.5],
        pos=[centre[0], 0.0, centre[2] - half[2] * 0.5],
        contype=0, conaffinity=0, group=col.GROUP_CAR_VISUAL, rgba=color, density=0.0,
    )  # fmt: skip
    body.add_geom(
        name=f"{pre}_cabin", type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[half[0] * 0.35, half[1] * 0.6, half[2] * 0.5],
        pos=[centre[0] - half[0] * 0.15, 0.0, centre[2] + half[2] * 0.5],
        contype=0, conaffinity=0, group=col.GROUP_CAR_VISUAL,
        rgba=[0.1, 0.1, 0.12, 1.0], density=0.0,
    )  # fmt: skip
    for tag, pos in zip(WHEELS, wheel_positions(p)):
        wname = f"{pre}_wheel_{tag}"
        body.add_geom(
            name=wname, type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[p.wheel_radius, p.wheel_width / 2.0, 0.0], pos=pos, quat=WHEEL_BASE_QUAT,
            contype=0, conaffinity=0, group=col.GROUP_CAR_VISUAL, rgba=look.wheel_rgba,
            density=0.0,
        )  # fmt: skip
        names.wheels.append(wname)
        sname = f"{pre}_support_{tag}"
        body.add_geom(
            name=sname, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[p.wheel_radius, 0.0, 0.0],
            pos=pos, contype=col.SUPPORT_CONTYPE, conaffinity=col.SUPPORT_CONAFFINITY,
            condim=1, priority=1, friction=[0.0, 0.0, 0.0], solref=list(look.support_solref),
            group=col.GROUP_HIDDEN, rgba=[0.2, 0.9, 0.2, 0.3], density=0.0,
        )  # fmt: skip
        names.supports.append(sname)
        if load_sensors:
            # a small sphere at the bottom of the support: the contact point with the road is
            # there (walls touch the chassis higher up)
            site = body.add_site(name=f"{pre}_load_{tag}_site", pos=[pos[0], pos[1], pos[2] - p.wheel_radius],
                                 size=[0.5 * p.wheel_radius, 0, 0], group=col.GROUP_HIDDEN)  # fmt: skip
            del site
            sensor = spec.add_sensor(name=f"{pre}_load_{tag}")
            sensor.type = mujoco.mjtSensor.mjSENS_TOUCH
            sensor.objtype = mujoco.mjtObj.mjOBJ_SITE
            sensor.objname = f"{pre}_load_{tag}_site"
            names.load_sensors.append(f"{pre}_load_{tag}")
    axle_z = -p.cg_height + p.wheel_radius
    names.front_axle = f"{pre}_front_axle"
    names.rear_axle = f"{pre}_rear_axle"
    body.add_site(name=names.front_axle, pos=[p.l_f, 0.0, axle_z], size=[p.wheel_radius * 0.3, 0, 0],
                  group=col.GROUP_HIDDEN)  # fmt: skip
    body.add_site(name=names.rear_axle, pos=[-p.l_r, 0.0, axle_z], size=[p.wheel_radius * 0.3, 0, 0],
                  group=col.GROUP_HIDDEN)  # fmt: skip

    lidar_z = centre[2] - half[2] + 2.0 * half[2] * lidar.height_fraction
    for k, angle in enumerate(lidar.angles()):
        sname = f"{pre}_lidar_{k}"
        body.add_site(name=sname, pos=[0.0, 0.0, lidar_z], quat=_quat_z_to(float(angle)),
                      size=[p.width * 0.02, 0, 0], group=col.GROUP_HIDDEN)  # fmt: skip
        names.lidar_sites.append(sname)
        if lidar.rangefinders:
            sensor = spec.add_sensor(name=f"{pre}_range_{k}")
            sensor.type = mujoco.mjtSensor.mjSENS_RANGEFINDER
            sensor.objtype = mujoco.mjtObj.mjOBJ_SITE
            sensor.objname = sname

    chase = body.add_camera(name=f"{pre}_chase", fovy=look.fovy)
    chase.pos = [-look.chase_distance * p.length, 0.0, look.chase_height * p.length]
    chase.quat = _camera_quat(look.chase_pitch)
    onboard = body.add_camera(name=f"{pre}_onboard", fovy=look.fovy)
    onboard.pos = [centre[0] + half[0] * 0.2, 0.0, centre[2] + half[2] * 1.2]
    onboard.quat = _camera_quat(look.onboard_pitch)
    names.cameras = [f"{pre}_chase", f"{pre}_onboard"]
    names.throttle, names.steer = (f"{pre}_{a}" for a in ACTUATORS)
    _add_input(spec, names.throttle, names.joint)
    _add_input(spec, names.steer, names.joint)
    return names
