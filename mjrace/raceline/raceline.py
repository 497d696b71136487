"""The :class:`Raceline` result object and :func:`compute_raceline`, the one entry point.

A racing line is stored two ways:

* as lateral offsets ``offset`` of the line from the centerline at the (uniform) centerline
  samples ``s_center`` -- what the planner's lanes and the optimiser work with;
* as a path of its own, :attr:`Raceline.path`, a :class:`~mjrace.tracks.track.Track` through
  the line's points whose widths are the distances to the track boundaries along the centerline
  normal (``w_left = w_left_center - e``, ``w_right = w_right_center + e``). So the racing line
  has the same interface as the centerline: ``path.to_frenet(xy, s_hint)`` gives the lateral
  error e1 to the line, ``path.heading(s)`` the reference heading for e2, ``path.curvature(s)``.

The arrays ``s, xy, psi, kappa, vx, ax`` sample the line uniformly in its own arc length ``s``;
``psi`` is the plain heading (radians, counter-clockwise from +x), not TUM's ``heading - pi/2``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mjrace.errors import RacelineError
from mjrace.raceline.clearance import keep_clear
from mjrace.raceline.config import RacelineConfig
from mjrace.raceline.ggv import GGV
from mjrace.raceline.mincurv import MinCurvatureSolver, build_corridor
from mjrace.raceline.speed_profile import lap_time as _lap_time
from mjrace.raceline.speed_profile import speed_profile_closed
from mjrace.tracks.track import Track, TrackSampling

#: Smallest width stored in :attr:`Raceline.path` (m); Track needs positive widths and a line
#: kept with zero clearance touches the boundary.
MIN_PATH_WIDTH_M = 1e-3


@dataclass
class LineEvaluation:
    """A closed line through given points, sampled and driven with a speed profile.

    Attributes:
        path: the line as a :class:`Track` (periodic arc-length spline).
        s, xy, psi, kappa: samples along the line's own arc length.
        vx, ax: the speed profile at the samples.
        lap_time: time for one lap (s).
    """

    path: Track
    s: np.ndarray
    xy: np.ndarray
    psi: np.ndarray
    kappa: np.ndarray
    vx: np.ndarray
    ax: np.ndarray
    lap_time: float


def evaluate_line(
    xy: np.ndarray,
    ggv: GGV,
    step: float,
    w_right: float | np.ndarray = 1.0,
    w_left: float | np.ndarray = 1.0,
    name: str = "raceline",
    v_min: float = 0.1,
) -> LineEvaluation:
    """Spline a closed line through ``xy``, sample it every ``step`` metres and drive it.

    The same procedure evaluates our line and any other (e.g. the racetrack database's), so that
    their lap times compare like for like.
    """
    sampling = TrackSampling(spline_step_m=min(0.5, step), lookup_step_m=min(0.25, step / 2))
    path = Track(xy, w_right, w_left, name=name, sampling=sampling)
    s = path.sample(step)
    kappa = path.curvature(s)
    vx, ax = speed_profile_closed(s, kappa, ggv, path.length)
    vx = np.maximum(vx, v_min)
    return LineEvaluation(
        path, s, path.xy(s), path.heading(s), kappa, vx, ax, _lap_time(s, vx, path.length)
    )


@dataclass
class Raceline:
    """A racing line with its speed profile.

    Attributes:
        path: the line as a Track (see the module docstring): Frenet frame, heading, curvature.
        s: ``(M,)`` arc length along the line (m), endpoint excluded.
        xy: ``(M, 2)`` positions.
        psi: ``(M,)`` heading, radians counter-clockwise from +x (plain heading).
        kappa: ``(M,)`` curvature (1/m, > 0 turning left).
        vx: ``(M,)`` speed (m/s).
        ax: ``(M,)`` longitudinal acceleration (m/s^2) on the segment to the next point.
        lap_time: lap time of the speed profile (s).
        s_center: ``(N,)`` centerline arc lengths of the offsets (empty if unknown).
        offset: ``(N,)`` lateral offset e of the line from the centerline (> 0 left).
        center_length: length of the centerline loop (m), for periodic ``offset_at``.
        width: the width kept clear (m).
        solve_time_s: wall time of the optimisation (QP solves and refinement).
        iterations: QP solves of the minimum-curvature line.
        curvature_error: last linearisation gap of the curvature (1/m).
        min_time: details of the minimum-time refinement (empty when off).
        clearance: the dense check against the boundaries (see :mod:`mjrace.raceline.clearance`):
            ``rounds`` (corrective solves) and ``min_clearance_m`` (smallest distance of the
            line's centre to a boundary); empty for a line read from a file.
        ggv: the g-g-v the speed profile used.
    """

    path: Track
    s: np.ndarray
    xy: np.ndarray
    psi: np.ndarray
    kappa: np.ndarray
    vx: np.ndarray
    ax: np.ndarray
    lap_time: float
    s_center: np.ndarray
    offset: np.ndarray
    center_length: float
    width: float = 0.0
    solve_time_s: float = 0.0
    iterations: int = 0
    curvature_error: float = 0.0
    min_time: dict[str, Any] = field(default_factory=dict)
    ggv: GGV | None = None
    clearance: dict[str, Any] = field(default_factory=dict)

    @property
    def length(self) -> float:
        """Length of the racing line loop (m)."""
        return float(self.path.length)

    def speed(self, s: np.ndarray | float) -> np.ndarray:
        """Speed (m/s) at arc length ``s`` along the line (periodic linear interpolation)."""
        sp_ = np.append(self.s, self.length)
        vp = np.append(self.vx, self.vx[0])
        return np.interp(np.mod(s, self.length), sp_, vp)

    def offset_at(self, s_center: np.ndarray | float) -> np.ndarray:
        """Lateral offset e (m, > 0 left) of the line from the centerline at centerline ``s``."""
        if len(self.s_center) == 0:
            raise RacelineError("this racing line has no offsets (read without its track)")
        # periodic interpolation: the samples need not start at s = 0 (a line read from a file)
        return np.interp(np.mod(s_center, self.center_length), self.s_center, self.offset,
                         period=self.center_length)

    def summary(self) -> dict[str, Any]:
        """The figures the CLI prints."""
        return {
            "lap_time_s": round(float(self.lap_time), 4),
            "length_m": round(self.length, 3),
            "max_abs_curvature": round(float(np.max(np.abs(self.kappa))), 6),
            "max_speed_mps": round(float(np.max(self.vx)), 3),
            "min_speed_mps": round(float(np.min(self.vx)), 3),
            "width_m": round(self.width, 4),
            "solve_time_s": round(self.solve_time_s, 4),
            "iterations": int(self.iterations),
            "curvature_error": float(self.curvature_error),
            "min_time": self.min_time,
            "clearance": self.clearance,
        }

    # -------------------------------------------------------------- I/O (see mjrace.raceline.io)
    def to_tum(self, path: str | Path) -> Path:
        """Write the TUM trajectory CSV ``s_m;x_m;y_m;psi_rad;kappa_radpm;vx_mps;ax_mps2``."""
        from mjrace.raceline.io import write_raceline

        return write_raceline(self, path)

    @classmethod
    def from_tum(
        cls, path: str | Path, track: Track | None = None, ggv: GGV | None = None
    ) -> Raceline:
        """Read a TUM trajectory CSV (see :func:`mjrace.raceline.io.read_raceline`)."""
        from mjrace.raceline.io import read_raceline

        return read_raceline(path, track=track, ggv=ggv)


def raceline_from_offsets(
    track: Track,
    s_center: np.ndarray,
    offset: np.ndarray,
    ggv: GGV,
    step: float,
    width: float = 0.0,
    v_min: float = 0.1,
) -> Raceline:
    """Build a :class:`Raceline` from offsets along the centerline normals."""
    xy = track.to_cartesian(s_center, offset)
    wl = np.maximum(track.width_left(s_center) - offset, MIN_PATH_WIDTH_M)
    wr = np.maximum(track.width_right(s_center) + offset, MIN_PATH_WIDTH_M)
    ev = evaluate_line(xy, ggv, step, wr, wl, name=f"{track.name}-raceline", v_min=v_min)
    return Raceline(
        ev.path, ev.s, ev.xy, ev.psi, ev.kappa, ev.vx, ev.ax, ev.lap_time,
        np.asarray(s_center, dtype=float), np.asarray(offset, dtype=float), float(track.length),
        width=float(width), ggv=ggv,
    )


def resolve_car(car: Any) -> Any:
    """``None`` stays ``None``; a name goes through ``mjrace.vehicle`` ``load_car``."""
    if car is None or not isinstance(car, str | Path):
        return car
    from mjrace.vehicle.params import load_car

    return load_car(car)


def compute_raceline(
    track: Track,
    width: float | None = None,
    car: Any = None,
    ggv: GGV | None = None,
    config: RacelineConfig | None = None,
) -> Raceline:
    """The racing line of ``track``: minimum curvature, then (optionally) a minimum-time refinement.

    Args:
        track: the track (its centerline and widths).
        width: total width the line keeps clear (its centre stays ``width/2`` from each
            boundary); default the car's width plus ``config.width_margin_m`` (at least
            ``config.width_margin_length_frac`` of the car's length).
        car: a ``CarParams`` or a car name; gives the default width and the default g-g-v.
        ggv: the g-g-v of the speed profile; default ``GGV.from_car(car)``.
        config: the settings.

    Raises:
        RacelineError: track narrower than ``width`` somewhere, QP failure or no convergence
            (the message names the place along the track); neither width nor car given.
    """
    cfg = config or RacelineConfig()
    params = resolve_car(car)
    if width is None:
        if params is None:
            raise RacelineError("give the width to keep clear or a car (whose width is used)")
        width = float(params.width) + max(cfg.width_margin_m, cfg.width_margin_length_frac * float(params.length))
    if ggv is None:
        if params is None:
            raise RacelineError("give a g-g-v limit or a car to derive it from")
        ggv = GGV.from_car(params)
    t0 = time.perf_counter()
    corridor = build_corridor(track, float(width), cfg)
    solver = MinCurvatureSolver(corridor, cfg)
    base = solver.solve()
    out_step = cfg.output_step_m or corridor.step

    def build(alpha: np.ndarray) -> Raceline:
        return raceline_from_offsets(
            track, corridor.s, alpha, ggv, out_step, float(width), cfg.v_min_mps
        )

    line = build(base.alpha)
    info: dict[str, Any] = {}
    if cfg.min_time:
        from mjrace.raceline.mintime import refine_min_time

        line, info = refine_min_time(track, corridor, solver, base, line, ggv, out_step, cfg)
    # The bounds hold at the QP's samples; keep_clear checks the line between them and solves
    # again on a tightened corridor where it comes closer than width/2 (mjrace.raceline.clearance).
    weight = float(info["best_weight"]) if info.get("accepted") else 0.0
    line, clear = keep_clear(
        track, corridor, lambda a: solver.solve(weight, a).alpha, line, build, cfg
    )
    line.clearance = clear
    line.solve_time_s = time.perf_counter() - t0
    line.iterations = base.iterations
    line.curvature_error = base.curvature_error
    line.min_time = info
    return line
