"""Vehicle parameter sets of the dynamic bicycle model (paper eq. 2) and their files.

A car is described by one YAML file in ``mjrace/assets/cars/`` (or any path) holding the fields of
:class:`CarParams`. Names follow the paper, except the rolling resistance, which the paper calls
``C_r`` and which clashes with the rear Pacejka ``C_r``: it is ``C_roll`` here.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import yaml

from mjrace import resources
from mjrace.errors import CarConfigError, UnknownNameError
from mjrace.vehicle.tire import curriculum_tire

#: Directory of the shipped parameter files.
CARS_DIR = resources.CARS_DIR

#: Gravity used for derived quantities (friction estimates); MuJoCo uses the model's gravity.
GRAVITY = 9.81


@dataclass(frozen=True)
class CarParams:
    """One car: eq. 2 coefficients, actuator ranges, low-speed blend, body geometry.

    Units are SI throughout (kg, m, s, N, rad). Forces of the Pacejka curves (``D_f``, ``D_r``)
    are the peak lateral force of one axle in newtons, as in Liniger et al. 2015.
    """

    name: str
    """Registry name (the file stem for shipped cars)."""
    m: float
    """Total mass (kg); the MuJoCo chassis gets exactly this mass."""
    I_z: float
    """Yaw moment of inertia about the centre of mass (kg m^2); MuJoCo's z inertia equals it."""
    l_f: float
    """Distance from the centre of mass to the front axle (m)."""
    l_r: float
    """Distance from the centre of mass to the rear axle (m)."""
    B_f: float
    """Front Pacejka stiffness factor B (1/rad)."""
    C_f: float
    """Front Pacejka shape factor C (-)."""
    D_f: float
    """Front Pacejka peak factor D: peak lateral force of the front axle (N)."""
    B_r: float
    """Rear Pacejka stiffness factor B (1/rad)."""
    C_r: float
    """Rear Pacejka shape factor C (-) (not rolling resistance: see ``C_roll``)."""
    D_r: float
    """Rear Pacejka peak factor D: peak lateral force of the rear axle (N)."""
    C_m1: float
    """Drivetrain gain: rear force per unit throttle at standstill (N)."""
    C_m2: float
    """Drivetrain speed loss: force lost per unit throttle and speed (N s/m)."""
    C_roll: float
    """Rolling resistance (N), applied against the direction of travel (paper's ``C_r``)."""
    C_d: float
    """Aerodynamic drag coefficient (N s^2/m^2): drag = C_d vx |vx|."""
    delta_max: float
    """Steering limit (rad): action steering 1 maps to +delta_max (left)."""
    v_max: float
    """Top speed used by planners and speed profiles (m/s)."""
    v_kin: float
    """Speed (m/s) below which the model blends toward the kinematic bicycle (fully dynamic above)."""
    v_kin_min: float
    """Speed (m/s) below which the model is purely kinematic (blend ramps v_kin_min -> v_kin)."""
    tau_kin: float
    """Time constant (s) pulling vy and omega to the kinematic values in the low-speed regime."""
    length: float
    """Body length (m), collision box and visual body."""
    width: float
    """Body width (m), collision box and visual body."""
    height: float
    """Body height (m) of the collision box."""
    wheel_radius: float
    """Wheel radius (m): support sphere radius and visual wheel; wheel spin = vx / radius."""
    wheel_width: float
    """Visual wheel width (m)."""
    track_width: float
    """Lateral distance between left and right wheel centres (m)."""
    cg_height: float
    """Height of the centre of mass above the ground at rest (m)."""
    physics_dt: float
    """Default physics step (s), chosen by the step study in docs/vehicle.md."""
    v_limit: float = 0.0
    """Top speed the drivetrain enforces (m/s), like an electronic speed limiter: the throttle's
    drive force fades linearly to zero over the last ``v_limit_band`` below it (when the
    throttle pushes in the direction of travel; braking is untouched). 0 turns it off, which
    is eq. 2 as printed."""
    v_limit_band: float = 1.0
    """Speed band (m/s) below ``v_limit`` over which the drive force fades out."""
    description: str = ""
    """One line on what the car is."""
    source: str = ""
    """Where the values come from (paper, code, derivation)."""

    def __post_init__(self) -> None:
        _check(self, "<CarParams>")

    @property
    def wheelbase(self) -> float:
        """l_f + l_r (m)."""
        return self.l_f + self.l_r

    @property
    def turning_radius(self) -> float:
        """Smallest kinematic turning radius ``wheelbase / tan(delta_max)`` (m)."""
        return self.wheelbase / math.tan(self.delta_max)

    def with_tire_scale(self, t_s: float) -> CarParams:
        """A copy whose Pacejka coefficients are the curriculum tire of eq. 4 at ``t_s``."""

        bf, cf, df = curriculum_tire(self.B_f, self.C_f, self.D_f, t_s)
        br, cr, dr = curriculum_tire(self.B_r, self.C_r, self.D_r, t_s)
        return dataclasses.replace(self, B_f=bf, C_f=cf, D_f=df, B_r=br, C_r=cr, D_r=dr)

    def to_dict(self) -> dict[str, Any]:
        """All fields as a plain dict (the file format)."""
        return dataclasses.asdict(self)


_STR_FIELDS = {"name", "description", "source"}
#: Fields that may be zero (losses); every other number must be strictly positive.
_NONNEG_FIELDS = {"C_m2", "C_roll", "C_d", "v_kin_min", "v_limit"}


def _check(p: CarParams, origin: str) -> None:
    for f in fields(p):
        value = getattr(p, f.name)
        if f.name in _STR_FIELDS:
            if not isinstance(value, str):
                raise CarConfigError(f"{origin}: field {f.name!r} must be a string, got {value!r}")
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise CarConfigError(f"{origin}: field {f.name!r} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise CarConfigError(f"{origin}: field {f.name!r} must be finite, got {value!r}")
        if f.name in _NONNEG_FIELDS:
            if value < 0:
                raise CarConfigError(f"{origin}: field {f.name!r} must be >= 0, got {value!r}")
        elif value <= 0:
            raise CarConfigError(f"{origin}: field {f.name!r} must be > 0, got {value!r}")
    if p.v_kin_min >= p.v_kin:
        raise CarConfigError(
            f"{origin}: field 'v_kin_min' ({p.v_kin_min}) must be below 'v_kin' ({p.v_kin})"
        )
    if p.v_limit > 0 and p.v_limit <= p.v_limit_band:
        raise CarConfigError(
            f"{origin}: field 'v_limit' ({p.v_limit}) must be 0 (off) or above 'v_limit_band' ({p.v_limit_band})"
        )
    if p.delta_max >= math.pi / 2:
        raise CarConfigError(f"{origin}: field 'delta_max' must be below pi/2 rad, got {p.delta_max}")
    if p.cg_height < p.wheel_radius * 0.5:
        raise CarConfigError(
            f"{origin}: field 'cg_height' ({p.cg_height}) must be at least half the wheel radius"
        )
    if p.track_width > p.width:
        raise CarConfigError(
            f"{origin}: field 'track_width' ({p.track_width}) must not exceed 'width' ({p.width})"
        )


def car_names() -> list[str]:
    """Names of the shipped cars (files in ``mjrace/assets/cars/``), sorted."""
    return sorted(p.stem for p in CARS_DIR.glob("*.yaml"))


def _from_mapping(data: Any, origin: str, default_name: str) -> CarParams:
    if not isinstance(data, dict):
        raise CarConfigError(f"{origin}: expected a mapping of field: value, got {type(data).__name__}")
    known = {f.name: f for f in fields(CarParams)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise CarConfigError(f"{origin}: unknown field(s) {unknown}; valid fields: {sorted(known)}")
    data = dict(data)
    data.setdefault("name", default_name)
    missing = [
        n
        for n, f in known.items()
        if n not in data and f.default is dataclasses.MISSING
    ]
    if missing:
        raise CarConfigError(f"{origin}: missing field(s) {missing}")
    for key, value in list(data.items()):
        if key not in _STR_FIELDS and isinstance(value, int) and not isinstance(value, bool):
            data[key] = float(value)
        elif key not in _STR_FIELDS and isinstance(value, str):
            try:  # YAML reads "27.8e-6" (no dot) as a string
                data[key] = float(value)
            except ValueError:
                raise CarConfigError(
                    f"{origin}: field {key!r} must be a number, got {value!r}"
                ) from None
    try:
        params = CarParams(**data)
    except CarConfigError as exc:
        raise CarConfigError(str(exc).replace("<CarParams>", origin, 1)) from None
    return params


def load_car(name_or_path: str | Path | CarParams) -> CarParams:
    """The parameters of a shipped car (by name) or of a YAML file (by path).

    Raises :class:`UnknownNameError` (listing the shipped names) for an unknown name and
    :class:`CarConfigError` (naming the file and field) for an invalid file.
    """
    if isinstance(name_or_path, CarParams):
        return name_or_path
    text = str(name_or_path)
    path = Path(text)
    if path.suffix in (".yaml", ".yml") or path.exists():
        if not path.exists():
            raise CarConfigError(f"{path}: car file not found")
        origin = str(path)
        default_name = path.stem
    else:
        path = CARS_DIR / f"{text}.yaml"
        if not path.exists():
            raise UnknownNameError(f"unknown car {text!r}; valid cars: {', '.join(car_names())}")
        origin = str(path)
        default_name = text
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise CarConfigError(f"{origin}: invalid YAML: {exc}") from None
    return _from_mapping(data, origin, default_name)
