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

This module is the file format only (arrays in, arrays out); :mod:`mjrace.raceline.line` turns
the rows into a :class:`~mjrace.raceline.line.Raceline` and back.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mjrace.errors import RacelineError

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


def write_trajectory(path: str | Path, data: np.ndarray, meta: str, precision: int = 6) -> Path:
    """Write ``data`` ``(M, 7)`` (the :data:`TUM_TRAJ_COLUMNS`) with the comment ``meta``."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    header = f"{meta}\n" + ";".join(TUM_TRAJ_COLUMNS)
    np.savetxt(out, data, delimiter=";", fmt=f"%.{precision}f", header=header, comments="# ")
    return out


def read_trajectory(path: str | Path) -> tuple[np.ndarray, float]:
    """The rows ``(M, 7)`` of a TUM trajectory CSV and the ``width_m=`` of its comment (0 if none).

    Raises:
        RacelineError: missing file, wrong header, wrong column count or a non-number (names the
            file and line), fewer than 4 points, or ``s_m`` not increasing.
    """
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
    s = data[:, 0]
    if np.any(np.diff(s) <= 0):
        bad = int(np.argmax(np.diff(s) <= 0)) + 1
        raise RacelineError(f"{src}: s_m not increasing at point {bad} (s = {s[bad]:g} m)")
    meta_width = 0.0
    for text in lines:
        if text.startswith("#") and "width_m=" in text:
            try:
                meta_width = float(text.split("width_m=")[1].split(";")[0])
            except ValueError:
                meta_width = 0.0
    return data, meta_width
