"""Racing line: minimum-curvature QP (with a minimum-time refinement), speed profile, lap time,
and the lane grid of the high-level planner.

Public API::

    from mjrace.raceline import compute_raceline, RacelineConfig, GGV, speed_profile, lap_time
    line = compute_raceline(track, width=0.5, ggv=GGV.flat(12.0, 12.0))
    line.path.to_frenet(xy)        # Frenet frame of the racing line
    line.speed(s), line.offset_at(s_center), line.to_tum("line.csv")
"""

from mjrace.raceline.config import RacelineConfig
from mjrace.raceline.ggv import GGV, GGVFromCarConfig
from mjrace.raceline.raceline import Raceline, compute_raceline, evaluate_line
from mjrace.raceline.speed_profile import lap_time, speed_profile

__all__ = [
    "GGV",
    "GGVFromCarConfig",
    "Raceline",
    "RacelineConfig",
    "compute_raceline",
    "evaluate_line",
    "lap_time",
    "speed_profile",
]
