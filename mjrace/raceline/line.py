"""The :class:`Raceline` result object: the line, its speed profile, and its TUM file.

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

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mjrace.errors import RacelineError
from mjrace.raceline.ggv import GGV
from mjrace.raceline.io import (
    PSI_NOTE,
    UNKNOWN_WIDTH_M,
    read_trajectory,
    write_trajectory,
)
from mjrace.raceline.speed_profile import lap_time as _lap_time
from mjrace.raceline.speed_profile import speed_profile_closed
from mjrace.raceline.terrain import terrain_along
from mjrace.tracks.track import Track, TrackSampling

#: Smallest width stored in :attr:`Raceline.path` (m); Track needs positive widths and a line
#: kept with zero clearance touches the boundary.
MIN_PATH_WIDTH_M = 1e-3
#: Largest spacing of the points of a written racing line (m; :func:`write_raceline`).
OUT_STEP_M = 1.0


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
    track: Track | None = None,
) -> LineEvaluation:
    """Spline a closed line through ``xy``, sample it every ``step`` metres and drive it.

    The same procedure evaluates our line and any other (e.g. the racetrack database's), so that
    their lap times compare like for like. With the ``track`` the line lies on, the speed
    profile takes its grade, banking and crests into its limits
    (:mod:`mjrace.raceline.terrain`; nothing changes on a flat track).
    """
    sampling = TrackSampling(spline_step_m=min(0.5, step), lookup_step_m=min(0.25, step / 2))
    path = Track(xy, w_right, w_left, name=name, sampling=sampling)
    s = path.sample(step)
    kappa = path.curvature(s)
    terrain = None if track is None else terrain_along(track, path.xy(s), path.heading(s), s, path.length)
    vx, ax = speed_profile_closed(s, kappa, ggv, path.length, terrain)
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
        ggv: the g-g-v the speed profile used.
        clearance: the dense check against the boundaries (see :mod:`mjrace.raceline.clearance`):
            ``rounds`` (corrective solves) and ``min_clearance_m`` (smallest distance of the
            line's centre to a boundary); empty for a line read from a file.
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

    # -------------------------------------------------------------- I/O (format: mjrace.raceline.io)
    def to_tum(self, path: str | Path, step_m: float | None = OUT_STEP_M) -> Path:
        """Write the TUM trajectory CSV ``s_m;x_m;y_m;psi_rad;kappa_radpm;vx_mps;ax_mps2``
        (points every ``step_m`` along the line, see :func:`write_raceline`)."""
        return write_raceline(self, path, step_m=step_m)

    @classmethod
    def from_tum(
        cls, path: str | Path, track: Track | None = None, ggv: GGV | None = None
    ) -> Raceline:
        """Read a TUM trajectory CSV (see :func:`read_raceline`)."""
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
    ev = evaluate_line(xy, ggv, step, wr, wl, name=f"{track.name}-raceline", v_min=v_min, track=track)
    return Raceline(
        ev.path, ev.s, ev.xy, ev.psi, ev.kappa, ev.vx, ev.ax, ev.lap_time,
        np.asarray(s_center, dtype=float), np.asarray(offset, dtype=float), float(track.length),
        width=float(width), ggv=ggv,
    )


def write_raceline(line: Raceline, path: str | Path, precision: int = 6,
                   step_m: float | None = OUT_STEP_M) -> Path:
    """Write ``line`` as a TUM trajectory CSV (format: :mod:`mjrace.raceline.io`).

    ``step_m``: the points are the line's own path (``line.path``, which passes through the
    solver's samples) every ``step_m`` metres or closer, with the speed and acceleration
    interpolated, when the solver's samples are farther apart; ``None`` writes the samples.
    Whoever reads the file splines its points their own way: through the solver's 3 m samples a
    chord-length cubic spline strayed 8 mm from the line the clearance was checked on and came
    to 0.240 m of YasMarina's boundary for a width of 0.5 m; through 1 m points the ways agree.
    """
    if step_m is not None and not step_m > 0:
        raise RacelineError(f"write_raceline: step_m must be > 0 (or None), got {step_m}")
    length = float(line.length)
    n = len(line.s)
    if step_m is not None and length / max(n, 1) > step_m:
        n = int(math.ceil(length / step_m))
        s = np.linspace(0.0, length, n, endpoint=False)
        xy = line.path.xy(s)
        psi = line.path.heading(s)
        kappa = line.path.curvature(s)
        vx = np.interp(s, line.s, line.vx, period=length)
        ax = np.interp(s, line.s, line.ax, period=length)
        data = np.column_stack([s, xy, psi, kappa, vx, ax])
    else:
        data = np.column_stack([line.s, line.xy, line.psi, line.kappa, line.vx, line.ax])
    meta = (
        f"mjrace raceline; {PSI_NOTE}; lap_time_s={line.lap_time:.4f}; "
        f"length_m={line.length:.4f}; width_m={line.width:.4f}"
    )
    return write_trajectory(path, data, meta, precision)


def read_raceline(path: str | Path, track: Track | None = None, ggv: GGV | None = None) -> Raceline:
    """Read a TUM trajectory CSV into a :class:`Raceline`.

    Args:
        path: the file.
        track: the track the line was computed on; gives the path's widths to the boundaries
            and the offsets from the centerline. Without it the widths are
            :data:`~mjrace.raceline.io.UNKNOWN_WIDTH_M` and :meth:`Raceline.offset_at` raises.
        ggv: if given, the speed profile is recomputed under it; otherwise the file's ``vx``
            and ``ax`` are kept.

    Raises:
        RacelineError: see :func:`mjrace.raceline.io.read_trajectory`.
    """
    src = Path(path)
    data, meta_width = read_trajectory(src)
    s, xy = data[:, 0], data[:, 1:3]
    if track is not None:
        s_c, e = track.to_frenet(xy)
        order = np.argsort(s_c)
        s_c, e = s_c[order], e[order]
        wl = np.maximum(track.width_left(s_c) - e, 1e-3)[np.argsort(order)]
        wr = np.maximum(track.width_right(s_c) + e, 1e-3)[np.argsort(order)]
        center_len = float(track.length)
    else:
        s_c = e = np.zeros(0)
        wl = wr = UNKNOWN_WIDTH_M
        center_len = 0.0
    step = float(np.median(np.diff(s)))
    pathtrack = Track(
        xy, wr, wl, name=src.stem,
        sampling=TrackSampling(spline_step_m=min(0.5, step), lookup_step_m=min(0.25, step / 2)),
    )
    # Keep the file's samples but measure s on the spline so that s and path agree.
    s_path, _ = pathtrack.to_frenet(xy)
    s_path = s_path - s_path[0]
    s_path = np.where(np.arange(len(s_path)) == 0, 0.0, np.mod(s_path, pathtrack.length))
    if np.any(np.diff(s_path) <= 0):
        s_path = s - s[0]
    vx, ax = data[:, 5], data[:, 6]
    if ggv is not None:
        terrain = None if track is None else terrain_along(track, xy, data[:, 3], s_path, pathtrack.length)
        vx, ax = speed_profile_closed(s_path, data[:, 4], ggv, pathtrack.length, terrain)
    lt = _lap_time(s_path, np.maximum(vx, 1e-3), pathtrack.length)
    return Raceline(
        pathtrack, s_path, xy, data[:, 3], data[:, 4], vx, ax, lt, s_c, e, center_len,
        width=meta_width, ggv=ggv,
    )
