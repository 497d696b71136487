"""Racing lines in the TUM trajectory CSV format.

One point per line, separator ``;``, after comment lines starting with ``#``; the last comment
line names the columns::

    # mjrace raceline; psi = plain heading (rad, counter-clockwise from +x, NOT TUM's heading - pi/2)
    # s_m;x_m;y_m;psi_rad;kappa_radpm;vx_mps;ax_mps2
    0.000000;-3.203116;1.282051;1.500796;0.000120;60.123;0.450
    ...

The loop is closed implicitly (the last point does not repeat the first). **psi convention**:
mjrace writes and reads the plain heading ``psi = atan2(dy, dx)``, the same as
``Track.heading``. TUM's own global trajectories use ``psi_tum = heading - pi/2`` (north = 0);
convert with :func:`heading_from_tum_psi` when importing one of theirs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mjrace.errors import RacelineError
from mjrace.raceline.ggv import GGV
from mjrace.raceline.speed_profile import lap_time, speed_profile_closed
from mjrace.tracks.track import Track

#: Column names of the TUM trajectory format, in order.
TUM_TRAJ_COLUMNS: tuple[str, ...] = (
    "s_m", "x_m", "y_m", "psi_rad", "kappa_radpm", "vx_mps", "ax_mps2",
)
#: The header comment naming the psi convention.
PSI_NOTE = "psi = plain heading (rad, counter-clockwise from +x, NOT TUM's heading - pi/2)"
#: Width given to the path of a racing line read without its track (the boundaries are unknown).
UNKNOWN_WIDTH_M = 1.0


def heading_from_tum_psi(psi_tum: np.ndarray) -> np.ndarray:
    """TUM's ``psi`` (north = 0) to the plain heading, wrapped to ``(-pi, pi]``."""
    h = np.asarray(psi_tum, dtype=float) + 0.5 * np.pi
    return np.arctan2(np.sin(h), np.cos(h))


def write_raceline(line, path: str | Path, precision: int = 6) -> Path:
    """Write ``line`` (a :class:`~mjrace.raceline.raceline.Raceline`) as a TUM trajectory CSV."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    data = np.column_stack([line.s, line.xy, line.psi, line.kappa, line.vx, line.ax])
    header = (
        f"mjrace raceline; {PSI_NOTE}; lap_time_s={line.lap_time:.4f}; "
        f"length_m={line.length:.4f}; width_m={line.width:.4f}\n" + ";".join(TUM_TRAJ_COLUMNS)
    )
    np.savetxt(out, data, delimiter=";", fmt=f"%.{precision}f", header=header, comments="# ")
    return out


def read_raceline(path: str | Path, track: Track | None = None, ggv: GGV | None = None):
    """Read a TUM trajectory CSV into a :class:`~mjrace.raceline.raceline.Raceline`.

    Args:
        path: the file.
        track: the track the line was computed on; gives the path's widths to the boundaries
            and the offsets from the centerline. Without it the widths are
            :data:`UNKNOWN_WIDTH_M` and :meth:`Raceline.offset_at` raises.
        ggv: if given, the speed profile is recomputed under it; otherwise the file's ``vx``
            and ``ax`` are kept.

    Raises:
        RacelineError: missing file, wrong header, wrong column count or a non-number (names the
            file and line).
    """
    from mjrace.raceline.raceline import Raceline

    src = Path(path)
    if not src.is_file():
        raise RacelineError(f"{src}: no such racing-line file")
    lines = src.read_text().splitlines()
    rows: list[list[float]] = []
    header_ok = False
    for lineno, text in enumerate(lines, start=1):
        stripped = text.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            cols = [c.strip() for c in stripped.lstrip("#").split(";")]
            if tuple(cols) == TUM_TRAJ_COLUMNS:
                header_ok = True
            continue
        if not header_ok:
            raise RacelineError(
                f"{src}:{lineno}: data before the header '# {';'.join(TUM_TRAJ_COLUMNS)}'"
            )
        parts = stripped.split(";")
        if len(parts) != len(TUM_TRAJ_COLUMNS):
            raise RacelineError(
                f"{src}:{lineno}: expected {len(TUM_TRAJ_COLUMNS)} columns, got {len(parts)}"
            )
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise RacelineError(f"{src}:{lineno}: not a number in {stripped!r}") from None
        if not all(np.isfinite(vals)):
            raise RacelineError(f"{src}:{lineno}: non-finite value in {stripped!r}")
        rows.append(vals)
    if len(rows) < 4:
        raise RacelineError(f"{src}: needs at least 4 points, got {len(rows)}")
    data = np.asarray(rows)
    s, xy = data[:, 0], data[:, 1:3]
    if np.any(np.diff(s) <= 0):
        bad = int(np.argmax(np.diff(s) <= 0)) + 1
        raise RacelineError(f"{src}: s_m not increasing at point {bad} (s = {s[bad]:g} m)")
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
    from mjrace.tracks.track import TrackSampling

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
        vx, ax = speed_profile_closed(s_path, data[:, 4], ggv, pathtrack.length)
    lt = lap_time(s_path, np.maximum(vx, 1e-3), pathtrack.length)
    meta_width = 0.0
    for text in lines:
        if text.startswith("#") and "width_m=" in text:
            try:
                meta_width = float(text.split("width_m=")[1].split(";")[0])
            except ValueError:
                meta_width = 0.0
    return Raceline(
        pathtrack, s_path, xy, data[:, 3], data[:, 4], vx, ax, lt, s_c, e, center_len,
        width=meta_width, ggv=ggv,
    )
