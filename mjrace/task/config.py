"""Configuration of the racing environments: one dataclass tree, with overrides.

``default_config()`` gives the configuration of ``HeadToHead-v0``; every environment constructor
takes ``config=`` and keyword overrides, e.g. ``gym.make("mjrace/HeadToHead-v0",
track="test-1", reward={"k_time": 1.0})``. Nested sections accept a dict of field overrides.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from mjrace.control.cbf_config import CBFConfig
from mjrace.control.targets import TargetConfig
from mjrace.errors import ConfigError
from mjrace.sim.lidar import LidarConfig
from mjrace.sim.race import RaceConfig
from mjrace.task.reward import RewardConfig


@dataclass(frozen=True)
class ObservationConfig:
    """What the observation holds and how it is normalised (see ``docs/envs.md``).

    Attributes:
        reference: ``"raceline"`` (e1, e2 to the racing line: the paper's method) or
            ``"centerline"`` (the Thakkar et al. baseline, no racing line information).
        v_scale_mps: vx and the target speed are divided by this.
        vy_scale_mps: vy is divided by this.
        omega_scale: yaw rate (rad/s) is divided by this.
        e_scale_m: lateral offsets (e1, the target lane offset) are divided by this.
        opponent_range_m: the opponent's relative position is divided by this and clipped to
            [-1, 1] (a far or absent opponent reads as (1, 0): far ahead).
        clip: every normalised entry is clipped to [-clip, clip] (the observation space bound).
    """

    reference: str = "raceline"
    v_scale_mps: float = 20.0
    vy_scale_mps: float = 5.0
    omega_scale: float = 5.0
    e_scale_m: float = 3.5
    opponent_range_m: float = 20.0
    clip: float = 5.0

    def __post_init__(self) -> None:
        if self.reference not in ("raceline", "centerline"):
            raise ConfigError(
                f"ObservationConfig.reference must be 'raceline' or 'centerline', got {self.reference!r}"
            )


@dataclass(frozen=True)
class ShieldConfig:
    """The CBF safety shield inside the environment (DESIGN.md "CBF", paper eq. 5).

    Attributes:
        enabled: filter the actions through the shield before they reach the car.
        cars: ``"ego"`` (car 0 only: the learner) or ``"all"``.
        shield: the shield's own parameters (:class:`~mjrace.control.cbf.CBFConfig`); its
            lambdas decay with the curriculum's ``t_s``.
        t_s: the shield's own curriculum value at the start (lambdas ``lambda_i0 (1 - t_s)``,
            eq. 6), independent of the tire's ``EnvConfig.t_s``; ``None`` follows
            ``EnvConfig.t_s`` (at ``t_s = 1`` the shield no longer interferes).
    """

    enabled: bool = False
    cars: str = "ego"
    shield: CBFConfig = field(default_factory=CBFConfig)
    t_s: float | None = None

    def __post_init__(self) -> None:
        if self.cars not in ("ego", "all"):
            raise ConfigError(f"ShieldConfig.cars must be 'ego' or 'all', got {self.cars!r}")
        if self.t_s is not None and not 0.0 <= self.t_s <= 1.0:
            raise ConfigError(f"ShieldConfig.t_s must be None or in [0, 1], got {self.t_s}")


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines a racing environment.

    Attributes:
        track: registry name or TUM CSV path of the track.
        track_scale: scale factor applied to a track file.
        car: vehicle parameter set (name in ``mjrace/assets/cars`` or a file path).
        n_cars: cars in the race (1: time trial, 2: head to head).
        physics_dt: physics step in seconds; ``None`` takes the car's validated default.
        control_dt: control period in seconds (one env step).
        t_s: curriculum parameter of the tire model (1: the real tire).
        raceline_width_m: width the racing line keeps clear; ``None``: car width plus margin.
        road_contact: what the cars stand on where the track has elevation or banking
            (:class:`~mjrace.sim.world.WorldOptions` ``road_contact``: ``"auto"``, ``"planes"``
            or ``"mesh"``).
        load_sensitivity: scale each axle's Pacejka peak by its normal load
            (:class:`~mjrace.sim.world.WorldOptions` ``load_sensitivity``; off: eq. 2 as printed).
        race: race rules (:class:`~mjrace.sim.race.RaceConfig`).
        lidar: lidar settings (:class:`~mjrace.sim.lidar.LidarConfig`).
        reward: reward weights (:class:`~mjrace.task.reward.RewardConfig`).
        observation: observation content and scales.
        target: high-level target source.
        cbf: the CBF safety shield (off by default; the curriculum turns it on in training).
        render_width: width of rendered frames in pixels.
        render_height: height of rendered frames in pixels.
    """

    track: str = "test-0"
    track_scale: float = 1.0
    car: str = "h2h"
    n_cars: int = 2
    physics_dt: float | None = None
    control_dt: float = 0.02
    t_s: float = 1.0
    raceline_width_m: float | None = None
    road_contact: str = "auto"
    load_sensitivity: bool = False
    race: RaceConfig = field(default_factory=RaceConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    target: TargetConfig = field(default_factory=TargetConfig)
    cbf: ShieldConfig = field(default_factory=ShieldConfig)
    render_width: int = 480
    render_height: int = 360

    def __post_init__(self) -> None:
        if self.n_cars < 1:
            raise ConfigError(f"EnvConfig.n_cars must be >= 1, got {self.n_cars}")
        if self.control_dt <= 0:
            raise ConfigError(f"EnvConfig.control_dt must be positive, got {self.control_dt}")
        if not 0.0 <= self.t_s <= 1.0:
            raise ConfigError(f"EnvConfig.t_s must be in [0, 1], got {self.t_s}")


def _replace(obj: Any, overrides: dict[str, Any], where: str) -> Any:
    """``obj`` with ``overrides``; a dict given for a dataclass field overrides it recursively."""
    names = {f.name for f in dataclasses.fields(obj)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ConfigError(f"unknown {where} option(s) {unknown}; valid: {sorted(names)}")
    resolved = {}
    for key, value in overrides.items():
        current = getattr(obj, key)
        if isinstance(value, dict) and dataclasses.is_dataclass(current):
            value = _replace(current, value, f"{where}.{key}")
        resolved[key] = value
    try:
        return dataclasses.replace(obj, **resolved)
    except TypeError as exc:
        raise ConfigError(f"bad {where} option: {exc}") from None


def make_config(config: EnvConfig | None = None, **overrides: Any) -> EnvConfig:
    """``config`` (default: :class:`EnvConfig()`) with keyword overrides applied.

    A section (``race``, ``lidar``, ``reward``, ``observation``, ``target``) may be given as a
    dataclass instance or as a dict of its fields to override.
    """
    return _replace(config or EnvConfig(), overrides, "environment")
