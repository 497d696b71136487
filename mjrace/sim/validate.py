"""Validation of the MuJoCo car against the reference ODE, and the physics-step study.

Four manoeuvres on flat ground, 4 s each, actions held per control step (zero-order hold):

* ``step_steer``: start at ``speed_fraction * v_max``, hold throttle, steer step at 0.5 s;
* ``sine_steer``: same start, sinusoidal steering;
* ``throttle``: full throttle from rest with slight steering (crosses the low-speed blend);
* ``braking``: full brake from speed through standstill into reverse, then coasting.

Steering amplitudes are set per car from a target lateral acceleration (a fraction of the
tire's peak grip), so the same manoeuvre is equally demanding for every car. The MuJoCo run is
compared with eq. 2 integrated by RK4 on a fine step: position error relative to the distance
travelled and yaw-rate error relative to the peak yaw rate.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from mjrace.sim.world import World
from mjrace.vehicle import dynamics
from mjrace.vehicle.params import CarParams, load_car

MANEUVERS = ("step_steer", "sine_steer", "throttle", "braking")


@dataclass(frozen=True)
class ValidationConfig:
    """Manoeuvre definitions and pass thresholds (the issue's acceptance numbers)."""

    duration: float = 4.0
    """Length of each manoeuvre (s)."""
    control_dt: float = 0.02
    """Control step (s); actions are held over it."""
    speed_fraction: float = 0.4
    """Initial speed of the steering and braking manoeuvres, as a fraction of v_max."""
    lateral_fraction: float = 0.5
    """Target lateral acceleration of the steering manoeuvres, fraction of (D_f + D_r) / m."""
    hold_throttle: float = 0.2
    """Throttle held during the steering manoeuvres."""
    step_time: float = 0.5
    """Time of the steering step (s)."""
    sine_period: float = 2.0
    """Period of the sine steer (s)."""
    launch_steer: float = 0.1
    """Steering action during the throttle and braking manoeuvres."""
    brake_overrun: float = 1.5
    """Braking lasts this multiple of the estimated stopping time, then coasts (reverses)."""
    brake_stop_fraction: float = 0.3
    """The braking start speed is capped so that the car stops within this fraction of the
    duration (eq. 2 brakes with the drivetrain force C_m1, weak for the full-size car)."""
    reference_substeps: int = 20
    """RK4 steps of the reference per control step."""
    max_position_error: float = 0.02
    """Pass: max position error / distance travelled."""
    max_yaw_rate_error: float = 0.05
    """Pass: max yaw-rate error / peak |yaw rate| of the reference."""
    study_dts: tuple[float, ...] = (0.0005, 0.001, 0.002, 0.0025, 0.004, 0.005, 0.01)
    """Physics steps tried by the step study (each divides control_dt)."""
    study_tolerance: float = 0.005
    """Step study: largest step whose trajectory stays within this fraction of the finest."""


def maneuver(name: str, p: CarParams, cfg: ValidationConfig) -> tuple[np.ndarray, np.ndarray]:
    """Initial pose ``(x, y, yaw, vx)`` and actions ``(N, 2)`` in [-1, 1] of manoeuvre ``name``."""
    n = int(round(cfg.duration / cfg.control_dt))
    t = np.arange(n) * cfg.control_dt
    v0 = cfg.speed_fraction * p.v_max
    a_lat = cfg.lateral_fraction * (p.D_f + p.D_r) / p.m
    steer = min(1.0, a_lat * p.wheelbase / max(v0, 1e-9) ** 2 / p.delta_max)
    acts = np.zeros((n, 2))
    if name == "step_steer":
        acts[:, 0] = cfg.hold_throttle
        acts[:, 1] = np.where(t >= cfg.step_time, steer, 0.0)
        pose = (0.0, 0.0, 0.0, v0)
    elif name == "sine_steer":
        acts[:, 0] = cfg.hold_throttle
        acts[:, 1] = steer * np.sin(2.0 * math.pi * t / cfg.sine_period)
        pose = (0.0, 0.0, 0.0, v0)
    elif name == "throttle":
        acts[:, 0] = 1.0
        acts[:, 1] = cfg.launch_steer
        pose = (0.0, 0.0, 0.0, 0.0)
    elif name == "braking":
        v0 = min(v0, cfg.brake_stop_fraction * cfg.duration * p.C_m1 / p.m)
        t_stop = v0 * p.m / p.C_m1
        acts[:, 0] = np.where(t < cfg.brake_overrun * t_stop, -1.0, 0.0)
        acts[:, 1] = cfg.launch_steer
        pose = (0.0, 0.0, 0.0, v0)
    else:
        raise ValueError(f"unknown manoeuvre {name!r}; valid: {', '.join(MANEUVERS)}")
    return np.array(pose), acts


def reference_trajectory(
    p: CarParams, pose: np.ndarray, acts: np.ndarray, cfg: ValidationConfig, t_s: float = 1.0
) -> np.ndarray:
    """Eq. 2 integrated by RK4: states ``(N + 1, 6)`` at the control steps."""
    s0 = np.array([pose[0], pose[1], pose[2], pose[3], 0.0, 0.0])
    u = acts * np.array([1.0, p.delta_max])
    return dynamics.rollout(s0, u, p, cfg.control_dt, t_s, substeps=cfg.reference_substeps)


def mujoco_trajectory(
    p: CarParams, pose: np.ndarray, acts: np.ndarray, cfg: ValidationConfig,
    physics_dt: float | None = None, t_s: float = 1.0,
) -> np.ndarray:  # fmt: skip
    """The MuJoCo car on flat ground: states ``(N + 1, 6)`` at the control steps."""
    with World(None, [p], physics_dt=physics_dt, control_dt=cfg.control_dt, t_s=t_s) as w:
        out = np.empty((len(acts) + 1, 6))
        out[0] = w.reset(poses=pose[None])[0]
        for i, a in enumerate(acts):
            w.step(a[None])
            out[i + 1] = w.car_states()[0]
        if w.diverged:
            raise RuntimeError(f"{p.name}: simulation diverged: {w.diverge_reason}")
    return out


def compare(test: np.ndarray, ref: np.ndarray) -> dict[str, float]:
    """Position error / distance travelled and yaw-rate error / peak yaw rate."""
    dist = float(np.linalg.norm(np.diff(ref[:, :2], axis=0), axis=1).sum())
    pos_err = float(np.linalg.norm(test[:, :2] - ref[:, :2], axis=1).max())
    peak_w = float(np.abs(ref[:, 5]).max())
    w_err = float(np.abs(test[:, 5] - ref[:, 5]).max())
    return {
        "distance_m": dist,
        "max_position_error_m": pos_err,
        "position_error_rel": pos_err / max(dist, 1e-12),
        "peak_yaw_rate": peak_w,
        "max_yaw_rate_error": w_err,
        "yaw_rate_error_rel": w_err / max(peak_w, 1e-12),
    }


def validate_car(
    car: str | CarParams, cfg: ValidationConfig | None = None, physics_dt: float | None = None
) -> dict:
    """Run the four manoeuvres for ``car``; a JSON-ready report with ``passed``."""
    cfg = cfg or ValidationConfig()
    p = load_car(car)
    with World(None, [p], physics_dt=physics_dt, control_dt=cfg.control_dt) as w:
        used_dt = w.physics_dt
    rows = {}
    for name in MANEUVERS:
        pose, acts = maneuver(name, p, cfg)
        ref = reference_trajectory(p, pose, acts, cfg)
        sim = mujoco_trajectory(p, pose, acts, cfg, used_dt)
        r = compare(sim, ref)
        r["finite"] = bool(np.isfinite(sim).all())
        r["passed"] = bool(
            r["finite"]
            and r["position_error_rel"] <= cfg.max_position_error
            and r["yaw_rate_error_rel"] <= cfg.max_yaw_rate_error
        )
        rows[name] = r
    return {
        "car": p.name,
        "physics_dt": used_dt,
        "control_dt": cfg.control_dt,
        "thresholds": {
            "position_error_rel": cfg.max_position_error,
            "yaw_rate_error_rel": cfg.max_yaw_rate_error,
        },
        "maneuvers": rows,
        "passed": all(r["passed"] for r in rows.values()),
    }


def step_study(car: str | CarParams, cfg: ValidationConfig | None = None) -> dict:
    """MuJoCo trajectories at each of ``cfg.study_dts`` against the finest: the largest step
    within ``study_tolerance`` (position error / distance) on every manoeuvre is recommended."""
    cfg = cfg or ValidationConfig()
    p = load_car(car)
    dts = sorted(cfg.study_dts)
    runs = {name: maneuver(name, p, cfg) for name in MANEUVERS}
    finest = {n: mujoco_trajectory(p, pose, acts, cfg, dts[0]) for n, (pose, acts) in runs.items()}
    rows = []
    for dt in dts[1:]:
        errs = {}
        for n, (pose, acts) in runs.items():
            try:
                sim = mujoco_trajectory(p, pose, acts, cfg, dt)
                errs[n] = compare(sim, finest[n])["position_error_rel"]
            except RuntimeError:
                errs[n] = math.inf
        worst = max(errs.values())
        rows.append({"physics_dt": dt, "worst_position_error_rel": worst, "per_maneuver": errs,
                     "within_tolerance": worst <= cfg.study_tolerance})  # fmt: skip
    ok = [r["physics_dt"] for r in rows if r["within_tolerance"]]
    # largest step such that it and every smaller step pass
    best: float = dts[0]
    for r in rows:
        if not r["within_tolerance"]:
            break
        best = float(r["physics_dt"])  # type: ignore[arg-type]
    return {
        "car": p.name,
        "reference_dt": dts[0],
        "tolerance": cfg.study_tolerance,
        "rows": rows,
        "passing_dts": ok,
        "recommended_dt": best,
        "config": asdict(cfg),
    }
