"""``RacePhysics``: a ``dm_control.mujoco.Physics`` over a :class:`~mjrace.sim.world.World`.

dm_control's ``Physics.from_model`` makes a new ``MjData``, but the tire forces of eq. 2 are
applied by the process-global control callback to the ``MjData`` the World registered
(:mod:`mjrace.vehicle.callback`, keyed by the data object). So instead of a second data, the
physics *adopts* the World's: ``dm_control.mujoco.wrapper.MjData`` wraps an existing
``mujoco.MjData`` without copying it, and :meth:`RacePhysics.from_world` builds the physics on
that wrapper. There is one model and one data: ``physics.model.ptr is world.model`` and
``physics.data.ptr is world.data``, every named accessor (``physics.named.data.qpos["car0_free"]``)
reads and writes the World's state, and the callback finds the data whoever steps it.

:meth:`RacePhysics.step` advances through :meth:`World.advance`, which calls ``mj_step`` (not
dm_control's legacy ``mj_step2``/``mj_step1`` split, which would apply the previous control
step's tire inputs during the first substep) and turns a MuJoCo warning into
``World.diverged`` (the task then ends the episode with ``SIM_DIVERGED``, as the Gymnasium
environment does) rather than raising ``PhysicsError``.
"""

from __future__ import annotations

from dm_control import mujoco as dm_mujoco
from dm_control.mujoco import wrapper

from mjrace.sim.world import World


class RacePhysics(dm_mujoco.Physics):
    """dm_control physics of a race: the World's own model and data, the World's stepping.

    Build it with :meth:`from_world`. The cars' inputs are written by the task
    (``RaceCore.before_step``); :meth:`step` holds them for ``nstep`` physics steps of
    ``world.physics_dt`` (``control.Environment`` asks for one control step's worth).
    """

    def __init__(self, world: World) -> None:
        if not isinstance(world, World):
            raise TypeError(
                f"RacePhysics is built on a mjrace World (RacePhysics.from_world(world)), got "
                f"{type(world).__name__}; from_model/from_xml_* would lose the tire forces"
            )
        self._world = world
        super().__init__(wrapper.MjData(world.data))

    @classmethod
    def from_world(cls, world: World) -> RacePhysics:
        """The physics of ``world``, sharing (not copying) its ``MjModel`` and ``MjData``."""
        return cls(world)

    @property
    def world(self) -> World:
        """The :class:`~mjrace.sim.world.World` whose model and data this physics wraps."""
        return self._world

    def car_states(self):
        """``(n_cars, 6)``: ``x, y, yaw`` (world) and ``vx, vy, omega`` (body frame)."""
        return self._world.car_states()

    def step(self, nstep: int = 1) -> None:
        """Advance ``nstep`` physics steps with the cars' current inputs (see the module
        docstring: a diverging simulation sets ``world.diverged`` instead of raising)."""
        self._world.advance(nstep)

    def render(self, *args, **kwargs):
        """``dm_control.mujoco.Physics.render``, after writing the wheels' spin and steering
        into the model (visual only: :meth:`World.sync_visuals`)."""
        self._world.sync_visuals()
        return super().render(*args, **kwargs)

    def copy(self, share_model: bool = False) -> dm_mujoco.Physics:
        """A plain ``dm_control.mujoco.Physics`` on a copy of the data, for inspection (e.g.
        inverse kinematics): it has no tire forces, so stepping it is not the race's physics."""
        return dm_mujoco.Physics(self.data._make_copy(share_model=share_model))
