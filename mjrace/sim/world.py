"""``World``: a track (or flat ground) and one or more eq. 2 cars in one MuJoCo model.

The world owns the compiled model, its data, and the registration of the cars' tire forces with
the process-global control callback (:mod:`mjrace.vehicle.callback`). Everything the step loop
needs (ids, addresses, coefficient tuples, array views) is cached at build time.

Conventions: actions are ``[throttle d, steering]`` in [-1, 1] per car (steering times
``delta_max``, positive to the left); :meth:`World.car_states` gives ``(x, y, yaw, vx, vy,
omega)`` per car with position and yaw in the world frame and velocities in the body frame.

The actions are the controls of the cars' actuators: :meth:`World.step` writes them into
``data.ctrl`` (car ``i`` at ``ctrl_adr[i]`` and ``ctrl_adr[i] + 1``), where the tire callback
reads them every physics step. Writing ``data.ctrl`` and calling ``mujoco.mj_step`` on
``world.model``/``world.data`` yourself drives the cars just the same (docs/vehicle.md).
"""

from __future__ import annotations

import dataclasses
import math
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import mujoco
import numpy as np

from mjrace import collision as col
from mjrace.errors import ConfigError
from mjrace.mjutil import compile_spec
from mjrace.sim import road_contact as rc
from mjrace.tracks.mjcf import add_skybox, add_track_to_spec
from mjrace.tracks.mjcf_config import TrackMjcfConfig
from mjrace.vehicle import callback as cb
from mjrace.vehicle.car_mjcf import WHEEL_BASE_QUAT, WHEELS, CarLook, CarNames, LidarLayout, add_car
from mjrace.vehicle.dynamics import model_coeffs
from mjrace.vehicle.params import CarParams, load_car
from mjrace.vehicle.tire import check_tire_scale

_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_CNSTRFULL,
    mujoco.mjtWarning.mjWARN_CONTACTFULL,
)


@dataclass(frozen=True)
class WorldOptions:
    """MuJoCo options of the world (measured in docs/vehicle.md)."""

    disable: tuple[str, ...] = (
        "mjDSBL_FRICTIONLOSS", "mjDSBL_LIMIT", "mjDSBL_EQUALITY", "mjDSBL_SPRING",
        "mjDSBL_DAMPER", "mjDSBL_AUTORESET",
    )  # fmt: skip
    """mjtDisableBit names to set: nothing in the model uses these features. AUTORESET is
    disabled so that a diverging simulation shows up (``World.diverged``) instead of being
    silently reset by MuJoCo. ``mjDSBL_ACTUATION`` is refused: MuJoCo then skips the control
    callback, the cars' only horizontal force."""
    solver_iterations: int = 50
    """Constraint solver iterations (contacts only; Newton converges in a few)."""
    ground_size: float = 2000.0
    """Half size (m) of the flat ground plane of a world without track."""
    spawn_spacing: float = 3.0
    """Default spacing of cars at reset, in car widths (side by side)."""
    visual_wheels: bool = True
    """Spin and steer the wheel geoms each control step (rendering only; ~10 us)."""
    tire_backend: str = "auto"
    """Who computes the tire forces inside ``mj_step``: ``"numba"`` (native code compiled from
    the same Python, :mod:`mjrace.vehicle.native_tire`), ``"python"`` (the plain-Python
    reference, :class:`~mjrace.vehicle.callback.TireForces`) or ``"auto"``: the environment
    variable ``MJRACE_TIRE_BACKEND`` when set, else python (numba costs ~115 MB of RSS per
    process; see :func:`mjrace.vehicle.callback.resolve_backend`). Both give the same forces to
    the last bit (tests/test_native_tire.py)."""

    road_contact: str = "auto"
    """What the cars' support spheres stand on where the track has elevation or banking:
    ``"planes"`` (one plane per support, tangent to the track's analytic surface under it and
    placed every control step: :mod:`mjrace.sim.road_contact`), ``"mesh"`` (the convex road
    pieces themselves, whose joints throw a car without suspension into the air at speed;
    kept to compare) or ``"auto"``: planes on such a track. A flat track is one plane either
    way (the same model as before the option)."""
    road: rc.RoadContactConfig = rc.RoadContactConfig()
    """How the tangent planes are placed (``road_contact`` planes only)."""
    load_sensitivity: bool = False
    """Scale each axle's Pacejka peak ``D`` by the normal load on its supports over the static
    one (touch sensors under the supports, read from the last physics step): a car over a crest
    grips less, one pressed into a banked corner or a dip more, and a wheel in the air not at
    all. Off by default: eq. 2 as printed, whose peaks are forces that do not depend on load."""

    def __post_init__(self) -> None:
        cb.resolve_backend(self.tire_backend)  # unknown name, or numba missing: ConfigError
        if self.road_contact not in rc.ROAD_CONTACTS:
            raise ConfigError(f"WorldOptions.road_contact must be one of {', '.join(rc.ROAD_CONTACTS)}, "
                              f"got {self.road_contact!r}")  # fmt: skip


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternion arrays (..., 4)."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=-1,
    )


class World:
    """A MuJoCo world of ``track`` (``None``: open flat ground, no walls) and ``cars``.

    Args:
        track: a :class:`mjrace.tracks.Track` or ``None``.
        cars: car names, parameter-file paths or :class:`CarParams`, one per car.
        physics_dt: physics step (s); default: the smallest ``physics_dt`` of the cars (from the
            step study), reduced if needed to divide ``control_dt``.
        control_dt: control step (s): one :meth:`step` holds the actions this long.
        lidar: the lidar fan (sites only; rays are cast by :mod:`mjrace.sim.lidar`).
        t_s: tire curriculum scale in [0, 1] (eq. 4), changeable with :meth:`set_tire_scale`.
        track_config: a :class:`mjrace.tracks.mjcf.TrackMjcfConfig`.
        look: cameras and colours of the cars.
        options: MuJoCo options.
    """

    def __init__(
        self,
        track=None,
        cars: Sequence[str | CarParams] = ("h2h", "h2h"),
        physics_dt: float | None = None,
        control_dt: float = 0.02,
        lidar: LidarLayout | None = None,
        t_s: float = 1.0,
        track_config=None,
        look: CarLook | None = None,
        options: WorldOptions | None = None,
    ) -> None:
        if isinstance(cars, str | CarParams):
            cars = [cars]
        if len(cars) < 1:
            raise ConfigError("World needs at least one car")
        self.cars: list[CarParams] = [load_car(c) for c in cars]
        self.n_cars = len(self.cars)
        self.track = track
        self.options = options or WorldOptions()
        self.lidar = lidar or LidarLayout()
        self.look = look or CarLook()
        self.control_dt, self.physics_dt, self.n_substeps = self._steps(physics_dt, control_dt)
        self._t_s = check_tire_scale(t_s)

        spec = self._build_spec(track_config)
        self.spec = spec
        self.model = compile_spec(spec)
        self.data = mujoco.MjData(self.model)
        self._cache_ids()
        self._forces = self._tire_forces(self.data)
        self._cb_key = cb.register(self._forces, self.model)
        self._finalizer = cb.finalizer(self, self._cb_key, self._forces)
        #: other MjData given this world's tire forces (:meth:`attach`), by ``id()``
        self._attached: dict[int, tuple[cb.AnyTireForces, weakref.finalize]] = {}
        self.last_actions = np.zeros((self.n_cars, 2))
        #: ``[geom1, geom2]`` of every contact of every physics step of the last
        #: :meth:`advance` (a pair in contact over several steps repeats)
        self.step_contacts: list[list[int]] = []
        self.diverged = False
        self.diverge_reason = ""
        self.np_random = np.random.default_rng()
        self.reset()

    # ------------------------------------------------------------------ build
    @staticmethod
    def _steps(physics_dt: float | None, control_dt: float) -> tuple[float, float, int]:
        if not (math.isfinite(control_dt) and control_dt > 0):
            raise ConfigError(f"control_dt must be a positive number of seconds, got {control_dt!r}")
        return control_dt, float("nan") if physics_dt is None else float(physics_dt), 0

    def _build_spec(self, track_config) -> mujoco.MjSpec:
        requested = self.physics_dt
        if math.isnan(requested):
            base = min(p.physics_dt for p in self.cars)
            n = max(1, math.ceil(self.control_dt / base - 1e-9))
            self.physics_dt = self.control_dt / n
        else:
            if not requested > 0:
                raise ConfigError(f"physics_dt must be positive, got {requested!r}")
            n = round(self.control_dt / requested)
            if n < 1 or abs(n * requested - self.control_dt) > 1e-9 * self.control_dt:
                raise ConfigError(
                    f"physics_dt {requested} must divide control_dt {self.control_dt} evenly"
                )
            self.physics_dt = self.control_dt / n
        self.n_substeps = n

        spec = mujoco.MjSpec()
        spec.modelname = "mjrace_world"
        spec.option.timestep = self.physics_dt
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
        spec.option.iterations = self.options.solver_iterations
        flags = 0
        for name in self.options.disable:
            if name == "mjDSBL_ACTUATION":
                raise ConfigError(
                    "MuJoCo flag mjDSBL_ACTUATION cannot be disabled in a World: it also skips the "
                    "control callback, so the cars would get no tire forces"
                )
            try:
                flags |= int(getattr(mujoco.mjtDisableBit, name))
            except AttributeError:
                raise ConfigError(f"unknown MuJoCo disable flag {name!r}") from None
        spec.option.disableflags = flags
        spec.visual.global_.offwidth = 1280
        spec.visual.global_.offheight = 720
        self._track_geoms = None
        self._planes = rc.uses_planes(self.options.road_contact, self.track)
        if self.track is not None:
            if self._planes:  # the cars stand on tangent planes: no collision pieces
                track_config = dataclasses.replace(track_config or TrackMjcfConfig(), road_pieces=False)
            self._track_geoms = add_track_to_spec(spec, self.track, track_config)
        else:
            add_skybox(spec)
            size = self.options.ground_size
            spec.add_texture(name="mjrace_grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                             builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=256, height=256,
                             rgb1=[0.3, 0.5, 0.25], rgb2=[0.27, 0.45, 0.22])  # fmt: skip
            mat = spec.add_material(name="mjrace_ground")
            mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "mjrace_grid"
            mat.texrepeat = [size / 2.0, size / 2.0]
            spec.worldbody.add_geom(
                name="ground", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[size, size, 1.0],
                contype=col.GROUND_CONTYPE, conaffinity=col.GROUND_CONAFFINITY,
                group=col.GROUP_ROAD, material="mjrace_ground", condim=1,
            )  # fmt: skip
            spec.worldbody.add_light(name="sun", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                                     pos=[0, 0, 50], dir=[0.3, 0.2, -1.0],
                                     diffuse=[0.8, 0.8, 0.8], castshadow=False)  # fmt: skip
        self._car_names: list[CarNames] = []
        for i, p in enumerate(self.cars):
            pose = (0.0, -i * self.options.spawn_spacing * p.width, 0.0)
            self._car_names.append(add_car(spec, p, i, pose, 0.0, self.lidar, self.look,
                                           load_sensors=self.options.load_sensitivity))  # fmt: skip
        if self._planes:
            for names in self._car_names:
                bodies = [rc.plane_body(names.body, w) for w in WHEELS]
                rc.add_planes(spec, names.supports, bodies, self.look.support_solref,
                              self.options.road, col.GROUP_HIDDEN)  # fmt: skip
        return spec

    def _cache_ids(self) -> None:
        m = self.model

        def gid(name: str) -> int:
            return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)

        names = self._car_names
        self.car_body_ids = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n.body) for n in names], dtype=int
        )
        joints = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n.joint) for n in names]
        self._qadr = np.array([m.jnt_qposadr[j] for j in joints], dtype=int)
        self._dadr = np.array([m.jnt_dofadr[j] for j in joints], dtype=int)
        self.chassis_geom_ids = np.array([gid(n.chassis) for n in names], dtype=int)
        self.wheel_geom_ids = np.array([[gid(w) for w in n.wheels] for n in names], dtype=int)
        self.lidar_site_ids = np.array(
            [[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in n.lidar_sites]
             for n in names],
            dtype=int,
        ).reshape(self.n_cars, self.lidar.n_rays)  # fmt: skip
        self.axle_site_ids = np.array(
            [[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in (n.front_axle, n.rear_axle)]
             for n in names],
            dtype=int,
        )  # fmt: skip
        tg = self._track_geoms
        if tg is not None:
            self.wall_geom_ids = np.array([gid(n) for n in tg.wall_left + tg.wall_right], dtype=int)
            self.ray_wall_geom_ids = np.array(
                [gid(n) for n in tg.wall_left_visual + tg.wall_right_visual if gid(n) >= 0],
                dtype=int,
            )
        else:
            self.wall_geom_ids = np.zeros(0, dtype=int)
            self.ray_wall_geom_ids = np.zeros(0, dtype=int)
        self._qidx = self._qadr[:, None] + np.arange(7)
        self._didx = self._dadr[:, None] + np.arange(6)
        # the cars' actuators: throttle then steering, car after car, one block of ctrl
        acts = [[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in (n.throttle, n.steer)]
                for n in names]  # fmt: skip
        self.ctrl_adr = np.array([t for t, _ in acts], dtype=int)
        lo = int(self.ctrl_adr[0])
        if [a for pair in acts for a in pair] != list(range(lo, lo + 2 * self.n_cars)):
            raise RuntimeError(f"car actuators are not one block of ctrl in car order: {acts}")
        self._ctrl = self.data.ctrl[lo : lo + 2 * self.n_cars].reshape(self.n_cars, 2)
        self._delta_max = np.array([p.delta_max for p in self.cars])
        self._wheel_r = np.array([p.wheel_radius for p in self.cars])
        self._cg = np.array([p.cg_height for p in self.cars])
        self._qadr_list = self._qadr.tolist()
        self._dadr_list = self._dadr.tolist()
        self._wheel_r_list = self._wheel_r.tolist()
        self._wheel_ids_flat = self.wheel_geom_ids.ravel()
        self._wheel_buf = np.zeros((self._wheel_ids_flat.size, 4))
        self._wheel_angle_list = [0.0] * self.n_cars
        self._road: rc.RoadContact | None = None
        if self._planes:
            sup = [[gid(g) for g in n.supports] for n in names]
            bodies = [[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, rc.plane_body(n.body, w))
                       for w in WHEELS] for n in names]  # fmt: skip
            self._road = rc.RoadContact(self.track, m, np.array(sup), np.array(bodies), self._dadr,
                                        self.control_dt, self.options.road)  # fmt: skip

    def _tire_forces(self, data: mujoco.MjData) -> cb.AnyTireForces:
        loads: dict = {}
        if self.options.load_sensitivity:
            m = self.model
            g = abs(float(m.opt.gravity[2]))
            adr = []
            for n in self._car_names:
                ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, s) for s in n.load_sensors]
                first = int(m.sensor_adr[ids[0]])
                if [int(m.sensor_adr[i]) for i in ids] != list(range(first, first + 4)):
                    raise RuntimeError(f"the load sensors of {n.body} are not consecutive in sensordata")
                adr.append(first)
            static = [(p.m * g * p.l_r / (p.l_f + p.l_r), p.m * g * p.l_f / (p.l_f + p.l_r)) for p in self.cars]
            loads = {"load_adr": adr, "static_loads": static}
        return cb.make_tire_forces(
            self.options.tire_backend, data, self.car_body_ids.tolist(), self._dadr.tolist(),
            [model_coeffs(p, self._t_s) for p in self.cars], self.ctrl_adr.tolist(),
            self._delta_max.tolist(), **loads,
        )  # fmt: skip

    # ------------------------------------------------------------------ state
    @property
    def t_s(self) -> float:
        """Current tire curriculum scale (eq. 4)."""
        return self._t_s

    def set_tire_scale(self, t_s: float) -> None:
        """Change the tire curriculum scale now (no recompile)."""
        self._t_s = check_tire_scale(t_s)
        coeffs = [model_coeffs(p, self._t_s) for p in self.cars]
        for forces in [self._forces] + [f for f, _ in self._attached.values()]:
            forces.coeffs = list(coeffs)

    @property
    def time(self) -> float:
        """Simulation time (s)."""
        return float(self.data.time)

    def default_poses(self) -> np.ndarray:
        """Start poses ``(x, y, yaw, vx)``: on a track side by side across s = 0 (car 0 left),
        on flat ground side by side at the origin facing +x."""
        poses = np.zeros((self.n_cars, 4))
        if self.track is None:
            for i, p in enumerate(self.cars):
                poses[i, 1] = -i * self.options.spawn_spacing * p.width
            return poses
        tr = self.track
        wl, wr = float(tr.width_left(0.0)), float(tr.width_right(0.0))
        offs = np.linspace(wl / 2.0, -wr / 2.0, self.n_cars) if self.n_cars > 1 else np.zeros(1)
        for i, e in enumerate(offs):
            poses[i, :2] = np.asarray(tr.to_cartesian(0.0, float(e))).reshape(2)
            poses[i, 2] = float(tr.heading(0.0))
        return poses

    def _surface_at(self, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """The road surface point under ``(x, y)`` on the branch a car heading ``yaw`` is on,
        and the surface's unit normal there."""
        tr = self.track
        s, e = tr.to_frenet(np.array([[x, y]]), yaw=np.array([yaw]))
        s, e = float(np.ravel(s)[0]), float(np.ravel(e)[0])
        point, normal = tr.surface_frames(np.array([s]), np.array([e]))
        return point[0], normal[0]

    def _ground_z(self, x: float, y: float, yaw: float) -> float:
        """Height of the road under ``(x, y)`` for a car heading ``yaw``: where the track
        crosses itself, on the branch the car points along (a car on the grid at a crossing
        stands on the lower road, not on the deck above it)."""
        tr = self.track
        if tr is None or tr.is_flat:
            return 0.0
        s, e = tr.to_frenet(np.array([[x, y]]), yaw=np.array([yaw]))
        s, e = float(np.ravel(s)[0]), float(np.ravel(e)[0])
        return float(tr.elevation(s)) + e * math.tan(float(tr.banking(s)))

    def reset(self, seed: int | None = None, poses: np.ndarray | Sequence | None = None) -> np.ndarray:
        """Reset time and state; place cars at ``poses`` ``(n_cars, 4)`` = ``(x, y, yaw, vx)``
        (or ``(n_cars, 3)``: standing still). Returns :meth:`car_states`."""
        if seed is not None:
            self.np_random = np.random.default_rng(seed)
        if poses is None:
            poses = self.default_poses()
        P = np.asarray(poses, dtype=float)
        if P.ndim != 2 or P.shape[0] != self.n_cars or P.shape[1] not in (3, 4):
            raise ValueError(
                f"poses must have shape ({self.n_cars}, 4) = (x, y, yaw, vx) per car, got {P.shape}"
            )
        if not np.isfinite(P).all():
            raise ValueError(f"poses must be finite, got {P.tolist()}")
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        for i in range(self.n_cars):
            x, y, yaw = P[i, :3]
            vx = P[i, 3] if P.shape[1] == 4 else 0.0
            a, b = self._qadr[i], self._dadr[i]
            if self._road is None:
                d.qpos[a : a + 3] = (x, y, self._ground_z(x, y, yaw) + self._cg[i])
                d.qpos[a + 3 : a + 7] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
                d.qvel[b : b + 3] = (vx * math.cos(yaw), vx * math.sin(yaw), 0.0)
            else:  # standing on the road surface, tilted with it, moving along it
                point, normal = self._surface_at(x, y, yaw)
                d.qpos[a : a + 3] = point + self._cg[i] * normal
                quat = rc.tilt_quat(tuple(normal), yaw)
                d.qpos[a + 3 : a + 7] = quat
                fwd = np.zeros(3)
                mujoco.mju_rotVecQuat(fwd, np.array([vx, 0.0, 0.0]), np.array(quat))
                d.qvel[b : b + 3] = fwd
        self.last_actions[:] = 0.0  # mj_resetData zeroed ctrl, the cars' inputs
        self._wheel_angle_list = [0.0] * self.n_cars
        self.step_contacts = []
        self.diverged = False
        self.diverge_reason = ""
        if self._road is not None:
            mujoco.mj_kinematics(m, d)  # where the supports are
            self._road.reset()
            self._road.place(d, yaw=P[:, 2])
        mujoco.mj_forward(m, d)
        self.sync_visuals()
        return self.car_states()

    def car_states(self) -> np.ndarray:
        """``(n_cars, 6)``: ``x, y, yaw`` (world) and ``vx, vy, omega`` (body frame)."""
        qp = self.data.qpos.tolist()
        qv = self.data.qvel.tolist()
        rows = []
        for a, b in zip(self._qadr_list, self._dadr_list):
            qw, qx, qy, qz = qp[a + 3], qp[a + 4], qp[a + 5], qp[a + 6]
            v0, v1, v2 = qv[b], qv[b + 1], qv[b + 2]
            exx = 1.0 - 2.0 * (qy * qy + qz * qz)
            exy = 2.0 * (qx * qy + qw * qz)
            rows.append((
                qp[a], qp[a + 1], math.atan2(exy, exx),
                exx * v0 + exy * v1 + 2.0 * (qx * qz - qw * qy) * v2,
                2.0 * (qx * qy - qw * qz) * v0 + (1.0 - 2.0 * (qx * qx + qz * qz)) * v1
                + 2.0 * (qy * qz + qw * qx) * v2,
                qv[b + 5],
            ))  # fmt: skip
        return np.array(rows)

    def slip_angles(self, states: np.ndarray | None = None) -> np.ndarray:
        """``(n_cars, 2)``: front and rear slip angles (rad) at the current state and steering.

        ``states`` (from :meth:`car_states` at the current state) saves recomputing them. The
        definitions are :func:`~mjrace.vehicle.dynamics.slip_angles`' in scalar ``math`` (this
        runs every control step; numpy costs ~30 us a car on one state).
        """
        rows = (self.car_states() if states is None else states).tolist()
        return np.array(self.slip_angle_rows(rows, range(self.n_cars)))

    def slip_angle_rows(self, rows: Sequence[Sequence[float]], cars: Sequence[int]) -> list[tuple[float, float]]:
        """``(alpha_f, alpha_r)`` of each car of ``cars``, from the rows of :meth:`car_states`
        as lists (the environments' per-step fast path of :meth:`slip_angles`)."""
        inputs = self._forces.inputs
        out = []
        for i in cars:
            _, _, _, vx, vy, w = rows[i]
            p, u = self.cars[i], inputs[i]
            safe = max(abs(vx), p.v_kin_min)
            sd = u[1] if vx >= 0.0 else -u[1]
            out.append((sd - math.atan((w * p.l_f + vy) / safe), math.atan((w * p.l_r - vy) / safe)))
        return out

    # ------------------------------------------------------------------ stepping
    def step(self, actions: np.ndarray | Sequence, *, validated: bool = False) -> None:
        """Hold ``actions`` ``(n_cars, 2)`` = ``[throttle, steering]`` in [-1, 1] (clipped) for
        one control step. A diverging simulation sets :attr:`diverged` instead of raising.

        ``validated=True`` skips the shape/finiteness checks and the clipping, for callers that
        already did both (the environments' :class:`~mjrace.task.core.RaceCore`). The same as
        :meth:`set_inputs` then :meth:`advance`."""
        self.set_inputs(actions, validated=validated)
        self.advance()

    def set_inputs(self, actions: np.ndarray | Sequence, *, validated: bool = False) -> None:
        """Write ``actions`` ``(n_cars, 2)`` into the cars' tire-force inputs (held by every
        physics step until the next call); ``validated`` as in :meth:`step`."""
        if validated:
            a = cast(np.ndarray, actions)  # validated callers pass the (n_cars, 2) array
        else:
            a = np.asarray(actions, dtype=float)
            if a.shape != (self.n_cars, 2):
                if a.size == 2 * self.n_cars:
                    a = a.reshape(self.n_cars, 2)
                else:
                    raise ValueError(
                        f"actions must have shape ({self.n_cars}, 2) = [throttle, steering] per "
                        f"car, got {a.shape}"
                    )
            if not np.isfinite(a).all():
                raise ValueError(f"actions must be finite, got {a.tolist()}")
            a = np.clip(a, -1.0, 1.0)
        self.last_actions[:] = a
        self._ctrl[:] = a  # the cars' actuators; the tire callback reads them every substep

    def advance(self, nstep: int | None = None) -> None:
        """Advance ``nstep`` physics steps (default: one control step) with the inputs of the
        last :meth:`set_inputs`. A diverging simulation sets :attr:`diverged` (and a diverged
        one is not stepped any more) instead of raising."""
        if self.diverged:
            return
        n = self.n_substeps if nstep is None else int(nstep)
        d = self.data
        if self._road is not None:
            self._road.place(d)
        warning = d.warning.number
        before = warning.tolist()
        # One physics step at a time, keeping every step's contacts: a car that bounces off a
        # wall (or another car) inside a control step and is clear of it at the end is in
        # contact in no control step's final state (a 19 m/s graze of a wall lasts ~10 ms, two
        # 5 ms steps). The same steps as mj_step(nstep=n), bit for bit.
        pairs: list[list[int]] = []
        m = self.model
        for _ in range(n):
            mujoco.mj_step(m, d)
            nc = d.ncon
            if nc:
                pairs += d.contact.geom[:nc].tolist()
        self.step_contacts = pairs
        # mj_step checks the state it starts from; these check the one it ends on (NaN, inf or
        # beyond mjMAXVAL: the same test, as warnings, for ~0.5 us instead of ~10 us of numpy)
        mujoco.mj_checkPos(self.model, d)
        mujoco.mj_checkVel(self.model, d)
        after = warning.tolist()
        if after != before:
            kind = next((k for k in _WARNINGS if after[k] != before[k]), None)
            if kind is not None:
                self._diverge(f"MuJoCo warning {kind.name} at t = {d.time:.3f} s")
        if self.options.visual_wheels and not self.diverged:
            self._update_wheels(self.control_dt if n == self.n_substeps else n * self.physics_dt)

    def _diverge(self, reason: str) -> None:
        self.diverged = True
        self.diverge_reason = reason

    def _update_wheels(self, dt: float) -> None:
        """Advance each car's wheel spin angle by ``vx * dt / r`` (every control step; the
        quaternions are written by :meth:`sync_visuals`, only when something renders)."""
        if not self.options.visual_wheels:
            return
        qp = self.data.qpos.tolist()
        qv = self.data.qvel.tolist()
        for i, (a, b) in enumerate(zip(self._qadr_list, self._dadr_list)):
            qw, qx, qy, qz = qp[a + 3], qp[a + 4], qp[a + 5], qp[a + 6]
            vx = ((1.0 - 2.0 * (qy * qy + qz * qz)) * qv[b] + 2.0 * (qx * qy + qw * qz) * qv[b + 1]
                  + 2.0 * (qx * qz - qw * qy) * qv[b + 2])  # fmt: skip
            self._wheel_angle_list[i] = (
                self._wheel_angle_list[i] + vx * dt / self._wheel_r_list[i]
            ) % (2.0 * math.pi)

    def sync_visuals(self) -> None:
        """Write the wheels' spin and the front wheels' steering into ``model.geom_quat``.

        mjrace's renderers (:mod:`mjrace.render.frames`) call this before drawing; call it
        yourself before rendering ``model``/``data`` with your own renderer or viewer. Writing
        the quaternions costs ~10 us, so the step loop only integrates the spin angles.
        """
        if not self.options.visual_wheels:
            return
        c = WHEEL_BASE_QUAT[0]  # base quaternion (c, c, 0, 0): cylinder axis along body y
        out: list[float] = []
        inputs = self._forces.inputs
        for i, th in enumerate(self._wheel_angle_list):
            cw, sw = math.cos(th / 2.0), math.sin(th / 2.0)
            rw, rx, ry, rz = cw * c, cw * c, sw * c, -sw * c  # spin(th about y) * base
            half = inputs[i][1] / 2.0
            cd, sd = math.cos(half), math.sin(half)
            front = (cd * rw - sd * rz, cd * rx - sd * ry, cd * ry + sd * rx, cd * rz + sd * rw)
            out += front + front + (rw, rx, ry, rz, rw, rx, ry, rz)
        buf = self._wheel_buf
        buf.ravel()[:] = out
        self.model.geom_quat[self._wheel_ids_flat] = buf

    # ------------------------------------------------------------------ other MjData
    def attach(self, data: mujoco.MjData) -> None:
        """Apply this world's tire forces to ``data`` too: another ``MjData`` of :attr:`model`
        (for example one per thread of a parallel ``mujoco.rollout``), whose cars then read
        their inputs from ``data.ctrl``, until :meth:`detach` or :meth:`close` (the world keeps
        ``data`` alive until then). :meth:`set_tire_scale` applies to it; everything else of the
        World (:meth:`step`, :meth:`car_states`, ...) works on :attr:`data` only."""
        if self.closed:
            raise ConfigError("attach: the world is closed")
        if not isinstance(data, mujoco.MjData) or data.model is not self.model:
            raise ConfigError(
                "attach needs an MjData of this world's model: mujoco.MjData(world.model)"
            )
        if data is self.data or id(data) in self._attached:
            return
        forces = self._tire_forces(data)
        key = cb.register(forces, self.model)
        self._attached[key] = (forces, cb.finalizer(self, key, forces))

    def detach(self, data: mujoco.MjData) -> None:
        """Stop applying tire forces to an :meth:`attach` ed ``data`` (no-op otherwise)."""
        entry = self._attached.get(id(data))
        if entry is not None and entry[0].data is data:
            del self._attached[id(data)]
            entry[1]()

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Unregister the tire forces (of :attr:`data` and of every :meth:`attach` ed data)
        from the control callback (also done on garbage collection). The world cannot be
        stepped meaningfully afterwards."""
        self._finalizer()
        for _, fin in self._attached.values():
            fin()
        self._attached.clear()

    @property
    def closed(self) -> bool:
        """True once :meth:`close` ran."""
        return not self._finalizer.alive

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        track = getattr(self.track, "name", None) if self.track is not None else None
        return (
            f"World(track={track!r}, cars={[p.name for p in self.cars]}, "
            f"physics_dt={self.physics_dt}, control_dt={self.control_dt})"
        )
