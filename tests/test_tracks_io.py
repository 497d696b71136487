"""TUM CSV reading/writing and every kind of bad input (API and CLI)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mjrace.cli import main
from mjrace.errors import TrackError
from mjrace.tracks.generator import generate_track, oval_track
from mjrace.tracks.io import read_tum, write_tum
from mjrace.tracks.track import Track
from mjrace.tracks.validate import validate_track

HEADER = "# x_m,y_m,w_tr_right_m,w_tr_left_m\n"


def _square_rows(n=40, r=20.0):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return [f"{r * np.cos(a):.4f},{r * np.sin(a):.4f},3.0,3.0" for a in t]


def _write(tmp_path: Path, rows, name="t.csv", header=HEADER) -> Path:
    p = tmp_path / name
    p.write_text(header + "\n".join(rows) + "\n")
    return p


def test_round_trip_and_scale(tmp_path):
    tr = generate_track(2, "ccw", "steep")
    p = write_tum(tr, tmp_path / "x.csv")
    assert p.read_text().startswith(HEADER)
    back = read_tum(p)
    assert back.name == "x"
    assert np.max(np.abs(back.points - tr.points)) < 1e-6
    assert back.length == pytest.approx(tr.length, abs=1e-3)
    s = tr.sample(1.0)
    assert np.max(np.linalg.norm(back.xy(s) - tr.xy(s), axis=1)) < 1e-4
    big = read_tum(p, scale=2.5, name="big")
    assert big.name == "big"
    assert big.length == pytest.approx(2.5 * tr.length, rel=1e-6)
    assert np.allclose(big.widths_at_points[0], 2.5 * tr.widths_at_points[0])


def test_reads_a_simple_circle(tmp_path):
    tr = read_tum(_write(tmp_path, _square_rows()))
    assert tr.direction == "ccw"
    assert tr.length == pytest.approx(2 * np.pi * 20, rel=1e-3)


@pytest.mark.parametrize(
    "rows, match",
    [
        (["0,0,1,1", "10,0,1,1", "10,10,1,1"], "at least 4"),
        (None, "line 5: column y_m: not a number: 'abc'"),
        (None, "line 4: column x_m: value must be finite"),
        (None, "line 3: expected 4 columns"),
        (None, "line 6: column w_tr_left_m: width must be positive"),
        (None, "line 7: column w_tr_right_m: width must be positive"),
        (None, "line 4: duplicate consecutive point"),
    ],
    ids=["too-few", "text", "nan", "columns", "zero-width", "negative-width", "duplicate"],
)
def test_bad_inputs_name_file_and_line(tmp_path, rows, match, request, capsys):
    base = _square_rows()
    case = request.node.callspec.id
    if rows is None:
        rows = list(base)
        if case == "text":
            rows[3] = "1.0,abc,3,3"
        elif case == "nan":
            rows[2] = "nan,1.0,3,3"
        elif case == "columns":
            rows[1] = "1.0,2.0,3.0"
        elif case == "zero-width":
            rows[4] = rows[4].rsplit(",", 1)[0] + ",0"
        elif case == "negative-width":
            parts = rows[5].split(",")
            rows[5] = ",".join([parts[0], parts[1], "-1", parts[3]])
        elif case == "duplicate":
            rows[2] = rows[1]
    p = _write(tmp_path, rows, name=f"{case}.csv")
    with pytest.raises(TrackError, match=match) as info:
        read_tum(p)
    assert str(p) in str(info.value)
    # the CLI: exit status 2, one line, no traceback
    assert main(["track", "check", str(p)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and str(p) in err
    assert len(err.strip().splitlines()) == 1


def test_cli_subprocess_exit_status_2_without_traceback(tmp_path):
    rows = _square_rows()
    rows[3] = "1.0,abc,3,3"
    p = _write(tmp_path, rows)
    proc = subprocess.run([sys.executable, "-m", "mjrace.cli", "track", "check", str(p)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and f"{p}, line 5" in proc.stderr


def _figure_eight(n=80, a=30.0):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.stack([a * np.sin(t), a * np.sin(t) * np.cos(t)], axis=1)


def test_figure_eight_is_rejected(tmp_path, capsys):
    # 183 m: no room for a bridge's ramps (tests/test_crossings.py has one that gets a bridge)
    xy = _figure_eight()
    rows = [f"{x:.4f},{y:.4f},2.0,2.0" for x, y in xy]
    p = _write(tmp_path, rows, name="eight.csv")
    with pytest.raises(TrackError, match=r"eight.csv.*no room for a bridge") as info:
        read_tum(p)
    assert "s=" in str(info.value)
    with pytest.raises(TrackError, match=r"eight.csv.*crosses itself"):
        read_tum(p, bridges=False)
    assert main(["track", "check", str(p)]) == 2
    err = capsys.readouterr().err
    assert "eight.csv" in err and "Traceback" not in err


def test_validate_folding_names_place():
    tr = oval_track(45.0, 25.0, width_m=7.0)
    validate_track(tr)
    wide = Track(tr.points, 14.0, 14.0, name="wide")  # inner width 14 m > R_min 13.9 m
    with pytest.raises(TrackError, match=r"'wide'.*folds at s=\d"):
        validate_track(wide)
    with pytest.raises(TrackError, match="below the minimum 20"):
        validate_track(tr, min_radius=20.0)


def test_missing_file_and_bad_scale(tmp_path):
    with pytest.raises(TrackError, match="no such track file"):
        read_tum(tmp_path / "nope.csv")
    p = _write(tmp_path, _square_rows())
    with pytest.raises(TrackError, match="scale"):
        read_tum(p, scale=0.0)
    with pytest.raises(TrackError, match="unknown header"):
        read_tum(_write(tmp_path, _square_rows(), name="h.csv", header="# x_m,y_m,width_m\n"))


def test_explicitly_closed_file_drops_the_repeat(tmp_path):
    rows = _square_rows()
    tr = read_tum(_write(tmp_path, rows + [rows[0]]))
    assert len(tr.points) == len(rows)


def test_scalar_widths_match_the_vectorised_ones():
    """Track.widths_at (the control loop's scalar path) equals width_left/width_right, on a
    track whose widths vary, at any s (wrapped, at the points, between them)."""
    from mjrace.tracks.track import Track

    u = np.linspace(0.0, 2.0 * np.pi, 60, endpoint=False)
    xy = np.column_stack([40.0 * np.cos(u), 25.0 * np.sin(u)])
    wl = 3.0 + np.sin(3 * u)
    wr = 4.0 + 0.5 * np.cos(5 * u)
    track = Track(xy, w_right=wr, w_left=wl, name="varying")
    s = np.concatenate([np.random.default_rng(1).uniform(-20.0, track.length + 20.0, 500),
                        track.s_points, [0.0, track.length]])
    got = np.array([track.widths_at(float(v)) for v in s])
    assert np.allclose(got[:, 0], track.width_left(s), atol=1e-12)
    assert np.allclose(got[:, 1], track.width_right(s), atol=1e-12)
    assert got[:, 0].min() < 2.2 and got[:, 0].max() > 3.8  # the widths really vary


def _kinked_circle_csv(path, radius: float = 30.0, width: float = 7.0, n: int = 80):
    """A circle of TUM rows with one point pushed outwards: the interpolated centerline's
    radius dips below the inner width there, as at kinks of real centerlines."""
    th = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    r = np.full(n, radius)
    r[20] += 0.3
    xy = np.stack([r * np.cos(th), r * np.sin(th)], axis=1)
    rows = ["# x_m,y_m,w_tr_right_m,w_tr_left_m"] + [f"{x:.4f},{y:.4f},{width},{width}" for x, y in xy]
    path.write_text("\n".join(rows) + "\n")
    return path


def test_folding_kink_is_repaired_and_reported(tmp_path):
    from mjrace.cli import main
    from mjrace.tracks.validate import validate_track

    f = _kinked_circle_csv(tmp_path / "kink.csv")
    with pytest.raises(TrackError, match="boundary folds"):
        read_tum(f, repair_folds=False)
    track = read_tum(f)
    assert track.import_notes and all("narrowed" in n for n in track.import_notes)
    validate_track(track)  # valid after the repair, with the strict cusp condition
    s = track.sample(0.25)
    kappa = track.curvature(s)
    w_inner = np.where(kappa > 0, track.width_left(s), track.width_right(s))
    assert np.max(np.abs(kappa) * w_inner) < 0.98
    # only the inner side near the kink changed: the outer width and far points keep 7 m
    wr, wl = track.widths_at_points
    assert np.count_nonzero(np.minimum(wr, wl) < 7.0) <= 6
    assert np.max(np.maximum(wr, wl)) == pytest.approx(7.0)
    assert main(["track", "check", str(f)]) == 0


def test_clean_file_is_not_repaired(tmp_path):
    f = tmp_path / "circle.csv"
    th = np.linspace(0.0, 2 * np.pi, 60, endpoint=False)
    rows = ["# x_m,y_m,w_tr_right_m,w_tr_left_m"] + [
        f"{40 * np.cos(t):.4f},{40 * np.sin(t):.4f},5,5" for t in th]
    f.write_text("\n".join(rows) + "\n")
    track = read_tum(f)
    assert track.import_notes == []
    wr, wl = track.widths_at_points
    assert np.all(wr == 5.0) and np.all(wl == 5.0)
