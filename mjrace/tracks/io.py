"""Read and write tracks in the TUM racetrack-database CSV format.

The format (https://github.com/TUMFTM/racetrack-database) is one centerline point per line::

    # x_m,y_m,w_tr_right_m,w_tr_left_m
    -1.109596,0.066431,5.076,5.462
    ...

The loop is closed implicitly: the last point connects back to the first and is not repeated.
mjrace extends the format with two optional trailing columns ``z_m`` (elevation) and
``bank_rad`` (banking, positive when the left edge is higher), announced in the header; a file
with the standard four columns reads as a flat track.

Every problem is reported as a :class:`~mjrace.errors.TrackError` that names the file and the
line (1-based, as an editor shows it).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from mjrace.errors import TrackError
from mjrace.tracks.crossings import add_bridges
from mjrace.tracks.repair import narrow_folding_widths
from mjrace.tracks.track import Track
from mjrace.tracks.validate import ValidationConfig, validate_track

#: The TUM header columns, and mjrace's optional extras.
TUM_COLUMNS: tuple[str, ...] = ("x_m", "y_m", "w_tr_right_m", "w_tr_left_m")
EXTRA_COLUMNS: tuple[str, ...] = ("z_m", "bank_rad")

#: Validation applied to files. Surveyed centerlines of real circuits reach the fold condition
#: ``|kappa| w = 1`` over a few centimetres because of noise in the data (the Norisring hairpin:
#: 1.0007 at full scale, up to 1.05 once scaled by 0.1, where the spline knots fall elsewhere).
#: Such an excess makes a sub-centimetre kink in the inner boundary, not a crossing, so files
#: tolerate up to 10 %; self-intersections of the boundaries are never tolerated.
FILE_VALIDATION = ValidationConfig(fold_margin=1.1)


def _parse_header(line: str, path: Path, lineno: int) -> int:
    names = [c.strip() for c in line.lstrip("#").split(",")]
    for n_cols in (4, 5, 6):
        if tuple(names) == (TUM_COLUMNS + EXTRA_COLUMNS)[:n_cols]:
            return n_cols
    raise TrackError(
        f"{path}, line {lineno}: unknown header {line.strip()!r}; expected "
        f"'# {','.join(TUM_COLUMNS)}' (optionally followed by ',z_m,bank_rad')"
    )


def read_tum(
    path: str | Path,
    scale: float = 1.0,
    name: str | None = None,
    validate: bool = True,
    validation: ValidationConfig | None = None,
    repair_folds: bool = True,
    bridges: bool = True,
) -> Track:
    """Read a TUM-format centerline CSV into a :class:`Track`.

    Args:
        path: the CSV file.
        scale: factor applied to positions, widths and elevation (e.g. 0.1 to race a full-size
            circuit with a small car).
        name: track name (default: the file stem).
        validate: run :func:`~mjrace.tracks.validate.validate_track` (self-intersecting or
            folding boundaries); the error names the file.
        validation: tolerances of that check (default :data:`FILE_VALIDATION`).
        repair_folds: narrow inner widths that would fold at kinks of the centerline
            (:func:`~mjrace.tracks.repair.narrow_folding_widths`) before validating; each change
            is listed in the track's ``import_notes``. ``False``: refuse such a file.
        bridges: a flat file whose centerline crosses itself (Suzuka's figure eight) gets a
            bridge over each crossing (:func:`~mjrace.tracks.crossings.add_bridges`, listed in
            ``import_notes``). ``False``: refuse such a file, naming the crossing.

    Raises:
        TrackError: missing file, bad header, wrong column count, text/NaN/inf in a number
            column, non-positive widths, duplicate consecutive points, fewer than 4 points or an
            invalid geometry; the message names the file and the line or the place along s.
    """
    path = Path(path)
    if not (math.isfinite(scale) and scale > 0):
        raise TrackError(f"{path}: scale factor must be positive and finite, got {scale}")
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise TrackError(f"{path}: no such track file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TrackError(f"{path}: cannot read track file: {exc}") from None
    n_cols = 4
    rows: list[list[float]] = []
    linenos: list[int] = []
    header_seen = False
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            if not header_seen and not rows and "x_m" in line:
                n_cols = _parse_header(line, path, lineno)
                header_seen = True
            continue
        cells = [c.strip() for c in line.split(",")]
        if len(cells) != n_cols:
            raise TrackError(
                f"{path}, line {lineno}: expected {n_cols} columns "
                f"({','.join((TUM_COLUMNS + EXTRA_COLUMNS)[:n_cols])}), got {len(cells)}"
            )
        values = []
        for col, cell in zip((TUM_COLUMNS + EXTRA_COLUMNS)[:n_cols], cells):
            try:
                v = float(cell)
            except ValueError:
                raise TrackError(f"{path}, line {lineno}: column {col}: not a number: {cell!r}") from None
            if not math.isfinite(v):
                raise TrackError(f"{path}, line {lineno}: column {col}: value must be finite, got {cell!r}")
            values.append(v)
        for col, v in zip(TUM_COLUMNS[2:4], values[2:4]):
            if v <= 0:
                raise TrackError(f"{path}, line {lineno}: column {col}: width must be positive, got {v:g}")
        if rows and values[0] == rows[-1][0] and values[1] == rows[-1][1]:
            raise TrackError(
                f"{path}, line {lineno}: duplicate consecutive point ({values[0]:g}, {values[1]:g}) "
                f"(same as line {linenos[-1]})"
            )
        rows.append(values)
        linenos.append(lineno)
    if len(rows) >= 2 and rows[0][:2] == rows[-1][:2]:
        rows.pop()  # an explicitly closed loop: drop the repeated first point
        linenos.pop()
    if len(rows) < 4:
        raise TrackError(f"{path}: a track needs at least 4 centerline points, got {len(rows)}")
    arr = np.asarray(rows, dtype=float) * 1.0
    geo = arr.copy()
    geo[:, :4] *= scale
    if n_cols >= 5:
        geo[:, 4] *= scale
    try:
        track = Track(
            geo[:, :2],
            geo[:, 2],
            geo[:, 3],
            z=geo[:, 4] if n_cols >= 5 else None,
            bank=geo[:, 5] if n_cols >= 6 else None,
            name=name or path.stem,
        )
        notes: list[str] = []
        if repair_folds:
            track, repairs = narrow_folding_widths(track)
            notes = [r.describe() for r in repairs]
        track.import_notes = notes
        if bridges and track.is_flat:
            c = (validation or FILE_VALIDATION).crossing  # heights scale with the track
            c = dataclasses.replace(c, clearance_m=c.clearance_m * scale, margin_m=c.margin_m * scale)
            track, _ = add_bridges(track, c)
        if validate:
            validate_track(track, config=validation or FILE_VALIDATION)
    except TrackError as exc:
        raise TrackError(f"{path}: {exc}") from None
    return track


def write_tum(track: Track, path: str | Path, precision: int = 6) -> Path:
    """Write ``track`` as TUM CSV at its input points (closed implicitly).

    Elevation and banking, if present, go into the extra ``z_m`` and ``bank_rad`` columns.
    Returns the path written.
    """
    path = Path(path)
    wr, wl = track.widths_at_points
    cols = [track.points[:, 0], track.points[:, 1], wr, wl]
    names = list(TUM_COLUMNS)
    if not track.is_flat:
        cols += [track.elevation(track.s_points), track.banking(track.s_points)]
        names += list(EXTRA_COLUMNS)
    data = np.stack(cols, axis=1)
    path.parent.mkdir(parents=True, exist_ok=True)
    fmt = f"%.{precision}f"
    with path.open("w") as fh:
        fh.write("# " + ",".join(names) + "\n")
        np.savetxt(fh, data, fmt=fmt, delimiter=",")
    return path
