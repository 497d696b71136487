"""The paper's low-level reward, term by term, with every weight in :class:`RewardConfig`.

Terms (names are the keys of ``info["reward_terms"]``; DESIGN.md "Rewards"):

==============  ===========================================================================
``target``      ``k_target * exp(-d_tc)`` when a checkpoint is crossed, where ``d_tc`` is the
                distance to the high-level target at that checkpoint: the lateral miss of the
                target lane centre (in lane widths) plus the miss of the target speed window
                (in units of ``speed_scale_mps``).
``time``        ``-k_time * dt`` at each checkpoint crossing, ``dt`` the time since the
                previous checkpoint.
``swerve``      ``-k_swerve`` per step on a straight section while the car moves sideways
                relative to the track faster than ``swerve_rate_mps``.
``wall``        ``-k_wall_hit`` per reward ray shorter than ``h`` that ends on a wall.
``opponent``    ``-k_opp_1`` per reward ray shorter than ``h`` that ends on the opponent, and
                ``-k_opp_2`` more for each such ray that points forward (the set phi).
``brake_slip``  ``-k_brake`` when slower than the target speed window while not accelerating
                (``d <= 0``), and ``-k_slip * (alpha_f^2 + alpha_r^2)``.
``constraint``  ``-k_constraint * (C_right^2 + C_left^2)``, the CBF violation (zero when no
                shield runs).
``progress``    ``k_progress * ds``, metres of progress along the centerline. Not one of the
                paper's terms: a dense shaping term, 0 in the paper's configuration.
``crash``       ``-k_crash`` once, on the step the car's race ends by its own fault
                (:data:`FAULT_ENDS`: a wall contact that ends the episode, off track, the
                wrong way, stuck). Not one of the paper's terms: 0 in its configuration.
``lane_rule``   ``-k_lane_rule`` at a checkpoint crossing that the race counts as an illegal
                lane change (:mod:`mjrace.sim.lane_rule`: another lane than at the checkpoint
                before, on a straight, a rival near). The paper's ``swerve`` term only sees a
                fast sideways motion; a slow drift across a lane boundary next to a rival breaks
                the rule all the same. 0 in the paper's configuration.
==============  ===========================================================================
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mjrace.sim.lidar import HIT_OPPONENT, HIT_WALL
from mjrace.sim.race import EndReason

TERMS = ("target", "time", "swerve", "wall", "opponent", "brake_slip", "constraint", "progress", "crash",
         "lane_rule")
#: The ends of a car's race that are its own fault, which the ``crash`` term penalises.
FAULT_ENDS = (EndReason.WALL, EndReason.OFF_TRACK, EndReason.WRONG_WAY, EndReason.STUCK)


@dataclass(frozen=True)
class RewardConfig:
    """Weights and thresholds of the reward (see the module docstring for the terms).

    Attributes:
        k_target: reward for crossing a checkpoint exactly at the target.
        k_time: penalty per second between two checkpoints.
        k_swerve: penalty per step for swerving on a straight.
        swerve_rate_mps: lateral speed (relative to the centerline) that counts as swerving.
        k_wall_hit: penalty per reward ray closer than ``h_m`` to a wall.
        k_opp_1: penalty per reward ray closer than ``h_m`` to the opponent.
        k_opp_2: extra penalty per such ray among the front rays.
        h_m: the paper's lidar threshold ``h``, metres.
        k_brake: penalty per step for braking or coasting below the target speed window.
        speed_window_mps: half-width of the target speed window around the target speed.
        k_slip: penalty weight on ``alpha_f^2 + alpha_r^2`` (radians^2) per step.
        k_constraint: penalty weight on the CBF violation ``C_right^2 + C_left^2`` per step.
        k_progress: reward per metre of progress (dense shaping; 0 follows the paper).
        k_crash: penalty, once, when the car's race ends by its own fault (:data:`FAULT_ENDS`).
            0 follows the paper, where such an end costs only the rewards the car would have
            collected afterwards: at gamma 0.99 and 20 ms steps a horizon of ~2 s, cheap
            against the speed that causes it.
        k_lane_rule: penalty per illegal lane change (the race's lane-change rule). 0 follows
            the paper.
        lane_width_m: lateral miss is measured in units of this width in ``d_tc``.
        speed_scale_mps: speed miss beyond the window is measured in units of this in ``d_tc``.
        violation_cap: the CBF violation ``C_right^2 + C_left^2`` is capped at this value in the
            reward, so that one bad step cannot dominate a return (and the reward is bounded).
    """

    k_target: float = 1.0
    k_time: float = 0.5
    k_swerve: float = 0.01
    swerve_rate_mps: float = 1.5
    k_wall_hit: float = 0.05
    k_opp_1: float = 0.05
    k_opp_2: float = 0.1
    h_m: float = 0.6
    k_brake: float = 0.01
    speed_window_mps: float = 1.0
    k_slip: float = 0.05
    k_constraint: float = 0.1
    k_progress: float = 0.1
    k_crash: float = 0.0
    k_lane_rule: float = 0.0
    lane_width_m: float = 1.4
    speed_scale_mps: float = 4.0
    violation_cap: float = 100.0


def checkpoint_distance(
    e: float, v: float, e_target: float, v_target: float, cfg: RewardConfig
) -> float:
    """``d_tc``: how far a checkpoint crossing at ``(e, v)`` missed the target ``(e, v)``."""
    lat = abs(e - e_target) / cfg.lane_width_m
    dv = max(0.0, abs(v - v_target) - cfg.speed_window_mps) / cfg.speed_scale_mps
    return math.hypot(lat, dv)


def reward_terms(
    cfg: RewardConfig,
    *,
    crossed: int,
    checkpoint_dt: float,
    d_tc: float,
    on_straight: bool,
    lateral_rate: float,
    ray_ranges: Sequence[float],
    ray_hits: Sequence[int],
    front: Sequence[bool],
    speed: float,
    v_target: float,
    throttle: float,
    alpha_f: float,
    alpha_r: float,
    violation_sq: float,
    progress: float,
    crashed: bool = False,
    illegal_lane_change: bool = False,
) -> dict[str, float]:
    """The reward terms of one car for one control step (their sum is the reward).

    ``ray_ranges`` and ``ray_hits`` are the ranges and hit classes of the car's *reward* rays
    (the lidar's ``reward_rays``), ``front`` marks the front ones among them (``front_mask``);
    plain sequences, as this runs for every car at every control step.
    """
    t: dict[str, float] = dict.fromkeys(TERMS, 0.0)
    if crossed:
        t["target"] = cfg.k_target * math.exp(-d_tc) * crossed
        t["time"] = -cfg.k_time * checkpoint_dt
    if on_straight and abs(lateral_rate) > cfg.swerve_rate_mps:
        t["swerve"] = -cfg.k_swerve
    n_wall = n_opp = n_opp_front = 0
    for r, h, f in zip(ray_ranges, ray_hits, front):
        if r <= cfg.h_m:
            if h == HIT_WALL:
                n_wall += 1
            elif h == HIT_OPPONENT:
                n_opp += 1
                n_opp_front += f
    t["wall"] = -cfg.k_wall_hit * n_wall
    t["opponent"] = -(cfg.k_opp_1 * n_opp + cfg.k_opp_2 * n_opp_front)
    brake = speed < v_target - cfg.speed_window_mps and throttle <= 0.0
    t["brake_slip"] = -(cfg.k_brake if brake else 0.0) - cfg.k_slip * (alpha_f**2 + alpha_r**2)
    t["constraint"] = -cfg.k_constraint * min(violation_sq, cfg.violation_cap)
    t["progress"] = cfg.k_progress * progress
    if crashed:
        t["crash"] = -cfg.k_crash
    if illegal_lane_change:
        t["lane_rule"] = -cfg.k_lane_rule
    return t


def reward_bounds(
    cfg: RewardConfig, *, n_reward_rays: int, n_front: int, max_step_m: float, max_dt_s: float
) -> tuple[float, float]:
    """Bounds of the per-step reward: ``(lowest, highest)``.

    Args:
        n_reward_rays: number of reward rays; ``n_front`` of them are front rays.
        max_step_m: the most progress a car can make in one control step (one checkpoint crossing
            at most per step is assumed: checkpoints are further apart than that).
        max_dt_s: the longest possible time between checkpoints (the race's time limit).
    """
    slip_max = 2.0 * np.pi**2  # each slip angle lies within (-pi, pi)
    low = -(
        cfg.k_time * max_dt_s
        + cfg.k_swerve
        + n_reward_rays * max(cfg.k_wall_hit, cfg.k_opp_1)
        + n_front * cfg.k_opp_2
        + cfg.k_brake
        + cfg.k_slip * slip_max
        + cfg.k_constraint * cfg.violation_cap
        + cfg.k_progress * max_step_m
        + cfg.k_crash
        + cfg.k_lane_rule
    )
    high = cfg.k_target + cfg.k_progress * max_step_m
    return float(low), float(high)
