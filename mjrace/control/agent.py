"""The one interface every controller implements, classical and learned.

An agent is told about the race once per episode through :meth:`Agent.reset` (an
:class:`AgentContext`: track, racing line, car parameters, its car index) and is then asked for an
action every control step through :meth:`Agent.act` with an :class:`AgentObservation`, which
holds both the privileged simulator state (for classical controllers) and the environment's
observation vector (for learned policies). The action is ``[throttle d, steering]`` in
``[-1, 1]``; steering is scaled by the car's ``delta_max``.

Agents are made by name through :func:`mjrace.agents.make_agent`; the registry lives in
:mod:`mjrace.agents`, above both the classical agents here and the learned ones, so that this
layer never imports the layers above it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike


@dataclass
class AgentContext:
    """What an agent knows about the race before it starts.

    Attributes:
        track: the :class:`mjrace.tracks.Track` raced on.
        car: the vehicle parameters of the agent's car (``mjrace.vehicle`` dataclass).
        index: the agent's car index in the world (0 is the ego car of the environments).
        raceline: the racing line (``mjrace.raceline`` result) or ``None`` when not available.
        control_dt: control period in seconds.
        n_cars: number of cars in the race.
        extras: anything else a specific agent needs (e.g. checkpoint layout, planner lanes).
    """

    track: Any
    car: Any
    index: int = 0
    raceline: Any = None
    control_dt: float = 0.02
    n_cars: int = 2
    extras: dict[str, Any] = field(default_factory=dict)


@dataclass
class AgentObservation:
    """What an agent sees at one control step.

    Attributes:
        states: ``(n_cars, 6)`` car states ``x, y, yaw, vx, vy, omega`` (world position and yaw,
            body-frame velocities, as in eq. 2 of the paper).
        index: the observing car's index into ``states``.
        time: race time in seconds.
        s: ``(n_cars,)`` progress along the centerline in metres (unwrapped: laps * length + s).
        vector: the environment's normalised observation vector for this car, if any.
        target: a high-level target ``(lane offset e on the centerline, speed)`` for a low-level
            tracker to follow instead of the racing line (set by a planner; ``None``: no target).
        lidar: ``(n_rays,)`` lidar ranges of this car in metres, if computed.
        path: a reference path for a low-level tracker, as a lateral offset from the centerline
            with its own speed profile (:class:`mjrace.control.offset_path.OffsetPath`); it
            replaces the lateral part of ``target`` (a planner's plan as a path).
    """

    states: np.ndarray
    index: int = 0
    time: float = 0.0
    s: np.ndarray | None = None
    vector: np.ndarray | None = None
    target: np.ndarray | None = None
    lidar: np.ndarray | None = None
    path: Any = None

    @property
    def ego(self) -> np.ndarray:
        """The observing car's state ``(6,)``."""
        return self.states[self.index]


@runtime_checkable
class Agent(Protocol):
    """A controller: ``reset`` once per episode, then ``act`` every control step."""

    name: str

    def reset(self, context: AgentContext, seed: int | None = None) -> None: ...

    def act(self, observation: AgentObservation) -> np.ndarray: ...


def clip_action(action: ArrayLike) -> np.ndarray:
    """An action as a float ``(2,)`` array clipped to ``[-1, 1]``."""
    return np.clip(np.asarray(action, dtype=float).reshape(2), -1.0, 1.0)
